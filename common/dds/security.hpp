#pragma once
// DDS Security for nanomrac's participants (docs/security.md): Fast DDS's builtin plugins
// — authentication builtin.PKI-DH (X.509 identities of one identity CA), access control
// builtin.Access-Permissions (a governance document for the domain, a permissions
// document per identity, both S/MIME-signed by the permissions CA), cryptography
// builtin.AES-GCM-GMAC — set as participant properties. The files come from
// deploy/make_dds_pki.sh's layout (a directory and an identity's name) or one by one.
//
// The process setting: `dds.security` of the YAML (set_security), else
// $NANOMRAC_DDS_SECURITY = "DIR:IDENTITY", else off (a developer's single host).
#include <string>
#include <vector>

namespace nanomrac::dds {

struct SecurityFiles {
  std::string identity_ca, permissions_ca, governance;  // the domain's
  std::string certificate, private_key, permissions;    // the identity's
  [[nodiscard]] bool enabled() const noexcept { return !certificate.empty(); }
};

/// The files of IDENTITY in a make_dds_pki.sh directory.
[[nodiscard]] SecurityFiles security_from_dir(const std::string& dir, const std::string& identity);
/// Parses "DIR:IDENTITY" (throws std::invalid_argument naming it).
[[nodiscard]] SecurityFiles parse_security(const std::string& spec);

/// Checks before any participant is made, so that a bad file is an error that names it:
/// every file exists and is readable; the CA files and the certificate parse as X.509, the
/// certificate is within its validity and issued by the identity CA; the key parses; the
/// two documents are S/MIME signed by the permissions CA. Throws std::invalid_argument.
void check_security(const SecurityFiles& f);

/// The security every Participant made from now on uses (disabled: the environment's).
void set_security(const SecurityFiles& f);
[[nodiscard]] SecurityFiles security();

/// The Fast DDS participant properties of f ("dds.sec.*", file:// URIs of absolute paths).
[[nodiscard]] std::vector<std::pair<std::string, std::string>> security_properties(const SecurityFiles& f);

}  // namespace nanomrac::dds
