#!/usr/bin/env bash
# A local PKI for mrac-gateway's TLS: a CA, a server certificate (and key) for the names
# given, and a client certificate for mutual TLS. For a lab's own machines; a site with a
# real CA uses its certificates instead.
#
#   deploy/make_certs.sh DIR [NAME|IP ...]   (default names: localhost 127.0.0.1)
#
# Writes DIR/ca.pem, ca.key, server.pem, server.key, client.pem, client.key (keys mode 600).
# Existing files are kept (idempotent): delete DIR to make new ones. EC P-256 keys,
# certificates valid 825 days (the server's has the names as subjectAltName).
set -euo pipefail
dir="${1:?usage: make_certs.sh DIR [NAME|IP ...]}"
shift
names=("$@")
((${#names[@]})) || names=(localhost 127.0.0.1)
mkdir -p "$dir"
cd "$dir"
umask 077
command -v openssl >/dev/null || { echo "make_certs.sh: openssl is missing (apt-get install openssl)" >&2; exit 1; }

san=""
for n in "${names[@]}"; do
  if [[ $n =~ ^[0-9.]+$ || $n == *:* ]]; then san+="IP:$n,"; else san+="DNS:$n,"; fi
done
san="${san%,}"

key() { [[ -f $1 ]] || openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [[ ! -f ca.pem ]]; then
  key ca.key
  openssl req -x509 -new -key ca.key -sha256 -days 825 -subj "/CN=nanomrac local CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" -out ca.pem
fi
issue() {  # name cn eku [san]
  local name=$1 cn=$2 eku=$3 alt=${4:-}
  [[ -f $name.pem ]] && return
  key "$name.key"
  local ext
  ext=$(mktemp)
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$eku"
    [[ -n $alt ]] && echo "subjectAltName=$alt"
  } >"$ext"
  openssl req -new -key "$name.key" -subj "/CN=$cn" -out "$name.csr"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 825 -sha256 \
    -extfile "$ext" -out "$name.pem" 2>/dev/null
  rm -f "$name.csr" "$ext"
}
issue server "${names[0]}" serverAuth "$san"
issue client "nanomrac lab client" clientAuth
chmod 644 ca.pem server.pem client.pem
echo "make_certs.sh: $dir: ca.pem, server.pem/.key ($san), client.pem/.key" >&2
