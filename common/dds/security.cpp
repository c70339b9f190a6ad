#include "dds/security.hpp"

#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/pkcs7.h>
#include <openssl/x509.h>
#include <openssl/x509_vfy.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>

namespace nanomrac::dds {

namespace {
std::mutex g_mu;
std::optional<SecurityFiles> g_security;

std::string openssl_error() {
  const unsigned long e = ERR_get_error();
  if (e == 0) return "no detail";
  char buf[256];
  ERR_error_string_n(e, buf, sizeof buf);
  ERR_clear_error();
  return buf;
}

void readable(const char* what, const std::string& path) {
  if (path.empty()) throw std::invalid_argument(std::string("dds.security: no ") + what + " file given");
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(std::string("dds.security: ") + what + " '" + path + "' is missing or unreadable");
}

using X509Ptr = std::unique_ptr<X509, decltype(&X509_free)>;
X509Ptr load_cert(const char* what, const std::string& path) {
  readable(what, path);
  std::unique_ptr<BIO, decltype(&BIO_free)> bio(BIO_new_file(path.c_str(), "r"), BIO_free);
  X509Ptr c(bio ? PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr) : nullptr, X509_free);
  if (!c) throw std::invalid_argument(std::string("dds.security: ") + what + " '" + path + "' is not a PEM X.509 certificate (" + openssl_error() + ")");
  return c;
}

void in_validity(const char* what, const std::string& path, X509* c) {
  if (X509_cmp_current_time(X509_get0_notAfter(c)) <= 0)
    throw std::invalid_argument(std::string("dds.security: ") + what + " '" + path + "' has expired");
  if (X509_cmp_current_time(X509_get0_notBefore(c)) >= 0)
    throw std::invalid_argument(std::string("dds.security: ") + what + " '" + path + "' is not valid yet");
}

// An S/MIME document signed by the CA in ca_path (as Fast DDS checks it at start).
void signed_by(const char* what, const std::string& path, const std::string& ca_path, X509* ca) {
  readable(what, path);
  std::unique_ptr<BIO, decltype(&BIO_free)> in(BIO_new_file(path.c_str(), "r"), BIO_free);
  BIO* content = nullptr;
  std::unique_ptr<PKCS7, decltype(&PKCS7_free)> p7(in ? SMIME_read_PKCS7(in.get(), &content) : nullptr, PKCS7_free);
  std::unique_ptr<BIO, decltype(&BIO_free)> content_owner(content, BIO_free);
  if (!p7) throw std::invalid_argument(std::string("dds.security: ") + what + " '" + path + "' is not an S/MIME signed document (" + openssl_error() + ")");
  std::unique_ptr<X509_STORE, decltype(&X509_STORE_free)> store(X509_STORE_new(), X509_STORE_free);
  X509_STORE_add_cert(store.get(), ca);
  std::unique_ptr<BIO, decltype(&BIO_free)> out(BIO_new(BIO_s_mem()), BIO_free);
  if (PKCS7_verify(p7.get(), nullptr, store.get(), content, out.get(), PKCS7_TEXT) != 1)
    throw std::invalid_argument(std::string("dds.security: ") + what + " '" + path + "' is not signed by the permissions CA '" +
                                ca_path + "' or was changed after signing (" + openssl_error() + ")");
}
}  // namespace

SecurityFiles security_from_dir(const std::string& dir, const std::string& identity) {
  namespace fs = std::filesystem;
  const fs::path d(dir), i = fs::path(dir) / identity;
  return {(d / "identity_ca.pem").string(), (d / "permissions_ca.pem").string(), (d / "governance.p7s").string(),
          (i / "cert.pem").string(),        (i / "key.pem").string(),            (i / "permissions.p7s").string()};
}

SecurityFiles parse_security(const std::string& spec) {
  const auto colon = spec.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == spec.size())
    throw std::invalid_argument("dds security '" + spec + "': expected DIR:IDENTITY (a deploy/make_dds_pki.sh directory and an identity in it)");
  return security_from_dir(spec.substr(0, colon), spec.substr(colon + 1));
}

void check_security(const SecurityFiles& f) {
  const X509Ptr id_ca = load_cert("identity_ca", f.identity_ca);
  const X509Ptr perm_ca = load_cert("permissions_ca", f.permissions_ca);
  const X509Ptr cert = load_cert("certificate", f.certificate);
  in_validity("identity_ca", f.identity_ca, id_ca.get());
  in_validity("permissions_ca", f.permissions_ca, perm_ca.get());
  in_validity("certificate", f.certificate, cert.get());
  {
    std::unique_ptr<X509_STORE, decltype(&X509_STORE_free)> store(X509_STORE_new(), X509_STORE_free);
    X509_STORE_add_cert(store.get(), id_ca.get());
    std::unique_ptr<X509_STORE_CTX, decltype(&X509_STORE_CTX_free)> ctx(X509_STORE_CTX_new(), X509_STORE_CTX_free);
    X509_STORE_CTX_init(ctx.get(), store.get(), cert.get(), nullptr);
    if (X509_verify_cert(ctx.get()) != 1)
      throw std::invalid_argument("dds.security: certificate '" + f.certificate + "' is not issued by the identity CA '" +
                                  f.identity_ca + "' (" + X509_verify_cert_error_string(X509_STORE_CTX_get_error(ctx.get())) + ")");
  }
  readable("private_key", f.private_key);
  {
    std::unique_ptr<BIO, decltype(&BIO_free)> bio(BIO_new_file(f.private_key.c_str(), "r"), BIO_free);
    std::unique_ptr<EVP_PKEY, decltype(&EVP_PKEY_free)> k(
        bio ? PEM_read_bio_PrivateKey(bio.get(), nullptr, nullptr, nullptr) : nullptr, EVP_PKEY_free);
    if (!k) throw std::invalid_argument("dds.security: private_key '" + f.private_key + "' is not a PEM private key");
    if (X509_check_private_key(cert.get(), k.get()) != 1)
      throw std::invalid_argument("dds.security: private_key '" + f.private_key + "' does not belong to certificate '" +
                                  f.certificate + "'");
  }
  signed_by("governance", f.governance, f.permissions_ca, perm_ca.get());
  signed_by("permissions", f.permissions, f.permissions_ca, perm_ca.get());
}

void set_security(const SecurityFiles& f) {
  std::lock_guard lock(g_mu);
  if (f.enabled()) g_security = f;
  else g_security.reset();
}

SecurityFiles security() {
  {
    std::lock_guard lock(g_mu);
    if (g_security) return *g_security;
  }
  const char* env = std::getenv("NANOMRAC_DDS_SECURITY");
  if (!env || !*env) return {};
  try {
    return parse_security(env);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("NANOMRAC_DDS_SECURITY: ") + e.what());
  }
}

std::vector<std::pair<std::string, std::string>> security_properties(const SecurityFiles& f) {
  const auto uri = [](const std::string& p) {
    return "file://" + std::filesystem::absolute(std::filesystem::path(p)).string();
  };
  return {{"dds.sec.auth.plugin", "builtin.PKI-DH"},
          {"dds.sec.auth.builtin.PKI-DH.identity_ca", uri(f.identity_ca)},
          {"dds.sec.auth.builtin.PKI-DH.identity_certificate", uri(f.certificate)},
          {"dds.sec.auth.builtin.PKI-DH.private_key", uri(f.private_key)},
          {"dds.sec.access.plugin", "builtin.Access-Permissions"},
          {"dds.sec.access.builtin.Access-Permissions.permissions_ca", uri(f.permissions_ca)},
          {"dds.sec.access.builtin.Access-Permissions.governance", uri(f.governance)},
          {"dds.sec.access.builtin.Access-Permissions.permissions", uri(f.permissions)},
          {"dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC"}};
}

}  // namespace nanomrac::dds
