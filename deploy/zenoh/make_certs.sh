#!/usr/bin/env bash
# Usage: make_certs.sh OUTDIR [CA_NAME]
#   CA_DIR=DIR         the CA's own folder (default OUTDIR.ca, beside OUTDIR): ca.pem and ca.key live there only
#   AGENTS=N           certificates for agents agent-1 .. agent-N (default 3)
#   IDENTITIES="..."   more node names, e.g. the agent hosts "host-1-100 host-101-200" (named by their UAVs)
#   ROUTER_IPS="..."   addresses other machines dial the router on (added to the router's certificate)
# Makes a CA in CA_DIR (ca.pem/ca.key), and in OUTDIR a copy of ca.pem, per-node certs <node>.pem / <node>.key
# (EC P-256, no passphrase, CN = node name) and per-node passwords <node>.password plus the router's users.txt
# ("user:password" lines) for zenoh's user/password authentication. OUTDIR never holds ca.key: no node needs it,
# and OUTDIR is what a user copies files from (`prl certs machine` picks one machine's). The router cert has SAN
# IP:127.0.0.1, DNS:localhost (clients verify the server name against the endpoint host). Run again, it keeps the
# CA and every node it has and adds only the missing ones (restart the router to let them in).
# Keep OUTDIR private and CA_DIR offline; never commit either.
set -euo pipefail
OUT=${1:?usage: make_certs.sh OUTDIR [CA_NAME]}
CA_NAME=${2:-prl-ca}
DAYS=${DAYS:-825}
NODES=(router world recorder supervisor)
for k in $(seq 1 "${AGENTS:-3}"); do NODES+=("agent-$k"); done
for n in ${IDENTITIES:-}; do NODES+=("$n"); done
umask 077
mkdir -p "$OUT"
CA=$(cd "$(dirname "${CA_DIR:-$OUT.ca}")" 2>/dev/null && pwd)/$(basename "${CA_DIR:-$OUT.ca}") || CA=${CA_DIR:-$OUT.ca}
mkdir -p "$CA"
cd "$OUT"
[ -f ca.key ] && { echo "make_certs.sh: $OUT holds a ca.key: move it into $CA (the CA's own folder) first" >&2; exit 1; }

# --- CA, in its own folder (kept if there is one) ---
if [ ! -f "$CA/ca.pem" ]; then
  [ -f ca.pem ] && { echo "make_certs.sh: $OUT has a ca.pem but $CA has no CA: give CA_DIR= the CA's folder" >&2; exit 1; }
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$CA/ca.key"
  openssl req -x509 -new -key "$CA/ca.key" -sha256 -days "$DAYS" -subj "/CN=${CA_NAME}" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -addext "subjectKeyIdentifier=hash" \
    -out "$CA/ca.pem"
fi
[ -f ca.pem ] || cp "$CA/ca.pem" ca.pem
[ -f users.txt ] || : > users.txt

# --- nodes (those it has not made yet) ---
for n in "${NODES[@]}"; do
  [ -f "$n.pem" ] && [ -f "$n.key" ] && [ -f "$n.password" ] && continue
  [ -f "$CA/ca.key" ] || { echo "make_certs.sh: $CA has no ca.key to sign $n with (give CA_DIR= the CA's folder)" >&2; exit 1; }
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$n.key"
  openssl req -new -key "$n.key" -subj "/CN=$n" -out "$n.csr"
  if [ "$n" = router ]; then
    SAN="subjectAltName=IP:127.0.0.1,DNS:localhost"
    for ip in ${ROUTER_IPS:-}; do SAN="$SAN,IP:$ip"; done
  else SAN="subjectAltName=DNS:$n"; fi
  cat > "$n.ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid,issuer
$SAN
EXT
  openssl x509 -req -in "$n.csr" -CA "$CA/ca.pem" -CAkey "$CA/ca.key" -CAserial "$CA/ca.srl" -CAcreateserial \
    -sha256 -days "$DAYS" -extfile "$n.ext" -out "$n.pem" 2>/dev/null
  rm -f "$n.csr" "$n.ext"
  openssl verify -CAfile ca.pem "$n.pem" >/dev/null
  pw=$(openssl rand -hex 16)
  printf '%s' "$pw" > "$n.password"
  grep -v "^$n:" users.txt > users.txt.new || true
  printf '%s:%s\n' "$n" "$pw" >> users.txt.new
  mv users.txt.new users.txt
done
chmod 644 ./*.pem "$CA/ca.pem"; chmod 600 ./*.key ./*.password users.txt "$CA/ca.key"
echo "certs in $(pwd): $(ls | tr '\n' ' '); the CA in $CA"
