#!/usr/bin/env bash
# A per-deployment PKI for DDS Security (OMG DDS Security 1.1, Fast DDS's builtin plugins
# PKI-DH, Access-Permissions, AES-GCM-GMAC): an identity CA and a permissions CA, one
# identity (certificate + key) per service, the domain's governance document and one
# permissions document per service, both signed by the permissions CA (S/MIME), as the
# specification requires.
#
#   deploy/make_dds_pki.sh DIR [--domain N] [--protection encrypt|sign] [--days D]
#
# Writes (keys mode 600; existing files are kept, delete DIR for a new PKI):
#   DIR/identity_ca.pem, DIR/permissions_ca.pem       the two CAs' certificates (public)
#   DIR/private/identity_ca.key, permissions_ca.key   the CAs' keys (keep offline in a lab)
#   DIR/governance.xml, DIR/governance.p7s            the domain's rules, and signed
#   DIR/<name>/cert.pem, key.pem                      each identity
#   DIR/<name>/permissions.xml, permissions.p7s       what it may publish and subscribe (made again when
#   DIR/<name>/permissions.rule                        topics.def changes it: the rule they were made from)
# for each identity of common/dds/topics.def (loop estimator plant gateway recorder launcher
# shell test).
#
# Governance: unauthenticated participants are refused, join access control on, discovery
# and liveliness encrypted, every nanomrac topic protected with --protection (default
# encrypt: each submessage AES-GCM; sign: each submessage GMAC, readable on the wire but not
# forgeable) — docs/security.md.
# Permissions = least privilege from the data flow (docs/services.md): the topic registry.
set -euo pipefail
dir=""
domain="*"
protection=encrypt
days=825
while (($#)); do
  case "$1" in
    --domain) domain="$2"; shift 2 ;;
    --protection) protection="$2"; shift 2 ;;
    --days) days="$2"; shift 2 ;;
    -*) echo "make_dds_pki.sh: unknown option $1" >&2; exit 2 ;;
    *) [[ -z $dir ]] || { echo "make_dds_pki.sh: one DIR only" >&2; exit 2; }; dir="$1"; shift ;;
  esac
done
[[ -n $dir ]] || { echo "usage: make_dds_pki.sh DIR [--domain N] [--protection encrypt|sign] [--days D]" >&2; exit 2; }
# The submessage (metadata protection) is encrypted or signed, which covers the payload in
# it; the payload is not protected a second time (data protection NONE): that protects
# payloads end to end through relays, which this system has none of, cost 45 % more per
# lockstep run here with encrypt, and Fast DDS 2.9's data protection SIGN fails every
# payload at the reader ("Error decoding encoded payload", seen here).
case "$protection" in encrypt) kind=ENCRYPT ;; sign) kind=SIGN ;;
  *) echo "make_dds_pki.sh: --protection '$protection' (allowed: encrypt, sign)" >&2; exit 2 ;; esac
[[ $domain == "*" || ($domain =~ ^[0-9]+$ && $domain -le 232) ]] ||
  { echo "make_dds_pki.sh: --domain '$domain' is out of range [0, 232]" >&2; exit 2; }
[[ $days =~ ^[0-9]+$ && $days -ge 1 && $days -le 3650 ]] ||
  { echo "make_dds_pki.sh: --days '$days' is out of range [1, 3650]" >&2; exit 2; }
command -v openssl >/dev/null || { echo "make_dds_pki.sh: openssl is missing (apt-get install openssl)" >&2; exit 1; }

# Who may publish and subscribe what: derived from the topic registry,
# common/dds/topics.def (each identity's certificate; each topic's publishers and
# subscribers; the identities that read every topic). Topics are nanomrac/<name>.
# (Fast DDS matches topic expressions with fnmatch and FNM_PATHNAME: '*' stops at '/'.)
registry="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/common/dds/topics.def"
[[ -r $registry ]] || { echo "make_dds_pki.sh: the topic registry $registry is missing" >&2; exit 1; }
declare -A PUB SUB READS_ALL
NAMES=()
ALL=""
re_identity='^NANOMRAC_IDENTITY\(([a-z]+), (true|false)\)$'
re_topic='^NANOMRAC_TOPIC\(k[A-Za-z]+, "([a-z/_]+)", [A-Za-z]+, [a-z]+, [a-z]+, "([a-z ]*)", "([a-z ]*)", [a-z_]+\)$'
while IFS= read -r line; do
  if [[ $line =~ $re_identity ]]; then
    NAMES+=("${BASH_REMATCH[1]}")
    READS_ALL[${BASH_REMATCH[1]}]=${BASH_REMATCH[2]}
    PUB[${BASH_REMATCH[1]}]="" SUB[${BASH_REMATCH[1]}]=""
  elif [[ $line =~ $re_topic ]]; then
    t=${BASH_REMATCH[1]}
    ALL+=" $t"
    for n in ${BASH_REMATCH[2]} ${BASH_REMATCH[3]}; do
      [[ -v "READS_ALL[$n]" ]] || { echo "make_dds_pki.sh: $registry: topic $t names '$n', not an identity" >&2; exit 1; }
    done
    for n in ${BASH_REMATCH[2]}; do PUB[$n]+=" $t"; done
    for n in ${BASH_REMATCH[3]}; do SUB[$n]+=" $t"; done
  elif [[ $line == NANOMRAC_* ]]; then
    echo "make_dds_pki.sh: $registry: cannot read the line '$line'" >&2; exit 1
  fi
done <"$registry"
((${#NAMES[@]} > 0)) && [[ -n $ALL ]] || { echo "make_dds_pki.sh: no identities or topics in $registry" >&2; exit 1; }
for n in "${NAMES[@]}"; do
  if [[ ${READS_ALL[$n]} == true ]]; then SUB[$n]=$ALL; fi
done

mkdir -p "$dir/private"
chmod 700 "$dir/private"
cd "$dir"
umask 077
key() { [[ -f $1 ]] || openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }
ca() {  # ca NAME CN
  [[ -f $1.pem ]] && return
  key "private/$1.key"
  openssl req -x509 -new -key "private/$1.key" -sha256 -days "$days" -subj "/O=nanomrac/CN=$2" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign,digitalSignature" \
    -out "$1.pem"
  chmod 644 "$1.pem"
}
ca identity_ca "nanomrac identity CA"
ca permissions_ca "nanomrac permissions CA"

sign() {  # sign IN.xml OUT.p7s: S/MIME, clear text, by the permissions CA
  openssl smime -sign -in "$1" -text -out "$2" -signer permissions_ca.pem -inkey private/permissions_ca.key
  chmod 644 "$2"
}

if [[ ! -f governance.p7s ]]; then
  domains=$([[ $domain == "*" ]] && echo "<id_range><min>0</min><max>232</max></id_range>" || echo "<id>$domain</id>")
  cat >governance.xml <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>$domains</domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
$(for expr in 'nanomrac/*' 'nanomrac/*/*'; do cat <<RULE
        <topic_rule>
          <topic_expression>$expr</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>$kind</metadata_protection_kind>
          <data_protection_kind>NONE</data_protection_kind>
        </topic_rule>
RULE
done)
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
XML
  chmod 644 governance.xml
  sign governance.xml governance.p7s
fi

topics() {  # topics "a b c": <topic> elements
  local t
  for t in $1; do printf '              <topic>nanomrac/%s</topic>\n' "$t"; done
}
for n in "${NAMES[@]}"; do
  mkdir -p "$n"
  if [[ ! -f $n/cert.pem ]]; then
    key "$n/key.pem"
    ext=$(mktemp)
    printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyAgreement\n' >"$ext"
    openssl req -new -key "$n/key.pem" -subj "/O=nanomrac/CN=$n" -out "$n/cert.csr"
    openssl x509 -req -in "$n/cert.csr" -CA identity_ca.pem -CAkey private/identity_ca.key -CAcreateserial \
      -days "$days" -sha256 -extfile "$ext" -out "$n/cert.pem" 2>/dev/null
    rm -f "$n/cert.csr" "$ext"
    chmod 644 "$n/cert.pem"
  fi
  # The permissions follow topics.def: made again (and signed) when the identity's rule changed
  # since they were made (a kept lab PKI after a topic gained a publisher), else kept.
  rule="domains=$domain publish=${PUB[$n]} subscribe=${SUB[$n]}"
  if [[ ! -f $n/permissions.p7s || "$(cat "$n/permissions.rule" 2>/dev/null)" != "$rule" ]]; then
    [[ -f $n/permissions.p7s ]] && echo "make_dds_pki.sh: $dir/$n: permissions made again from topics.def" >&2
    subject=$(openssl x509 -in "$n/cert.pem" -noout -subject -nameopt RFC2253 | sed 's/^subject=//')
    nb=$(date -u +%Y-%m-%dT%H:%M:%S)
    na=$(date -u -d "+$days days" +%Y-%m-%dT%H:%M:%S)
    domains=$([[ $domain == "*" ]] && echo "<id_range><min>0</min><max>232</max></id_range>" || echo "<id>$domain</id>")
    cat >"$n/permissions.xml" <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="nanomrac_$n">
      <subject_name>$subject</subject_name>
      <validity><not_before>$nb</not_before><not_after>$na</not_after></validity>
      <allow_rule>
        <domains>$domains</domains>
$([[ -z ${PUB[$n]} ]] || cat <<PUBLISH
        <publish>
          <topics>
$(topics "${PUB[$n]}")
          </topics>
        </publish>
PUBLISH
)
        <subscribe>
          <topics>
$(topics "${SUB[$n]}")
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
XML
    chmod 644 "$n/permissions.xml"
    sign "$n/permissions.xml" "$n/permissions.p7s"
    printf '%s\n' "$rule" >"$n/permissions.rule"
    chmod 644 "$n/permissions.rule"
  fi
done
echo "make_dds_pki.sh: $dir: identity and permissions CAs, governance ($kind), ${#NAMES[@]} identities" >&2
