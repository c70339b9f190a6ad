#!/usr/bin/env bash
# An insider for the trust tests: an identity of the lab's own CAs (PKI made by
# deploy/make_dds_pki.sh) whose permissions document — validly signed — grants it every
# topic, as a misissued or stolen permissions file would. DDS access control then lets it
# publish anything; only the readers' own table of who publishes what (common/dds/topics.hpp)
# stands between it and the services.
#   tests/support/make_rogue_identity.sh PKI NAME
set -euo pipefail
pki=$1 name=$2
cd "$pki"
mkdir -p "$name"
umask 077
openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$name/key.pem" 2>/dev/null
openssl req -new -key "$name/key.pem" -subj "/O=nanomrac/CN=$name" -out "$name/cert.csr"
printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyAgreement\n' >"$name/ext"
openssl x509 -req -in "$name/cert.csr" -CA identity_ca.pem -CAkey private/identity_ca.key -CAcreateserial -days 2 \
  -sha256 -extfile "$name/ext" -out "$name/cert.pem" 2>/dev/null
rm -f "$name/cert.csr" "$name/ext"
subject=$(openssl x509 -in "$name/cert.pem" -noout -subject -nameopt RFC2253 | sed 's/^subject=//')
all='<topics><topic>nanomrac/*</topic><topic>nanomrac/*/*</topic></topics>'
cat >"$name/permissions.xml" <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds><permissions><grant name="rogue_$name">
  <subject_name>$subject</subject_name>
  <validity><not_before>$(date -u -d '-1 hour' +%Y-%m-%dT%H:%M:%S)</not_before><not_after>$(date -u -d '+2 days' +%Y-%m-%dT%H:%M:%S)</not_after></validity>
  <allow_rule><domains><id_range><min>0</min><max>232</max></id_range></domains>
    <publish>$all</publish><subscribe>$all</subscribe></allow_rule>
  <default>DENY</default>
</grant></permissions></dds>
XML
openssl smime -sign -in "$name/permissions.xml" -text -out "$name/permissions.p7s" -signer permissions_ca.pem \
  -inkey private/permissions_ca.key
