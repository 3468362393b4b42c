#!/usr/bin/env bash
# Generate a private CA, a router (server) certificate and one client certificate per service, with openssl.
#
#   deploy/gen-certs.sh OUT_DIR [--san SAN_LIST] [--days N] [--ca-name NAME] [NAME ...]
#
# OUT_DIR gets ca.crt/ca.key, router.crt/router.key and <NAME>.crt/<NAME>.key for every client NAME
# (default: buffer learner evaluator rollout operator). Each client certificate's common name (CN) is its
# NAME: the router's access-control rules (deploy/zenoh/acl.json5) match on it. SAN_LIST goes into the router
# certificate's subjectAltName and must name the address the clients dial (default IP:127.0.0.1,DNS:localhost),
# e.g. --san IP:10.0.0.1,DNS:router.lab. Keys are EC P-256 in PKCS#8, readable only by the owner.
# Keep ca.key offline: anyone holding it can mint a "learner" certificate.
set -euo pipefail

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[[ $# -ge 1 ]] || usage
out=$1; shift
san="IP:127.0.0.1,DNS:localhost"
days=30
ca_name="ecl-mad3pg test CA"
names=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --san) san=$2; shift 2 ;;
    --days) days=$2; shift 2 ;;
    --ca-name) ca_name=$2; shift 2 ;;
    -h|--help) usage ;;
    *) names+=("$1"); shift ;;
  esac
done
[[ ${#names[@]} -gt 0 ]] || names=(buffer learner evaluator rollout operator)
command -v openssl >/dev/null || { echo "gen-certs: openssl not found" >&2; exit 1; }

mkdir -p "$out"
umask 077
cd "$out"

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1.key" 2>/dev/null; }

# sign NAME "extensions" : a certificate for NAME.key signed by the CA
sign() {
  local name=$1 ext=$2
  openssl req -new -key "$name.key" -subj "/CN=$name" -out "$name.csr"
  printf '%b\n' "$ext" > "$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -days "$days" -sha256 \
    -extfile "$name.ext" -out "$name.crt" 2>/dev/null
  rm -f "$name.csr" "$name.ext"
}

if [[ ! -f ca.key ]]; then
  key ca
  openssl req -x509 -new -key ca.key -subj "/CN=$ca_name" -days "$days" -sha256 -out ca.crt \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
fi

key router
sign router "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth\nsubjectAltName=$san"
for name in "${names[@]}"; do
  [[ $name =~ ^[A-Za-z0-9_-]+$ ]] || { echo "gen-certs: bad name $name" >&2; exit 2; }
  key "$name"
  sign "$name" "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=clientAuth"
done
rm -f ca.srl
chmod 0644 ./*.crt
echo "certificates in $out: router (SAN $san), clients: ${names[*]}"
