#!/usr/bin/env bash
# Usage: make_certs.sh OUTDIR [CA_NAME]
#   AGENTS=N           certificates for agents agent-1 .. agent-N (default 3)
#   IDENTITIES="..."   more node names, e.g. the agent hosts "host-1-100 host-101-200" (named by their UAVs)
#   ROUTER_IPS="..."   addresses other machines dial the router on (added to the router's certificate)
# Makes a CA (ca.pem/ca.key), per-node certs <node>.pem / <node>.key (EC P-256, no passphrase, CN = node
# name) and per-node passwords <node>.password plus the router's users.txt ("user:password" lines) for
# zenoh's user/password authentication. The router cert has SAN IP:127.0.0.1, DNS:localhost (clients
# verify the server name against the endpoint host). Run again on a folder that has its CA, it keeps the CA
# and every node it has and adds only the missing ones (restart the router to let them in).
# Keep OUTDIR private; never commit it.
set -euo pipefail
OUT=${1:?usage: make_certs.sh OUTDIR [CA_NAME]}
CA_NAME=${2:-prl-ca}
DAYS=${DAYS:-825}
NODES=(router world recorder supervisor)
for k in $(seq 1 "${AGENTS:-3}"); do NODES+=("agent-$k"); done
for n in ${IDENTITIES:-}; do NODES+=("$n"); done
mkdir -p "$OUT"; cd "$OUT"
umask 077

# --- CA (kept if there is one) ---
if [ ! -f ca.pem ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out ca.key
  openssl req -x509 -new -key ca.key -sha256 -days "$DAYS" -subj "/CN=${CA_NAME}" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -addext "subjectKeyIdentifier=hash" \
    -out ca.pem
  : > users.txt
fi

# --- nodes (those it has not made yet) ---
for n in "${NODES[@]}"; do
  [ -f "$n.pem" ] && [ -f "$n.key" ] && [ -f "$n.password" ] && continue
  [ -f ca.key ] || { echo "make_certs.sh: $OUT has no ca.key to sign $n with (make it where the CA is)" >&2; exit 1; }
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
  openssl x509 -req -in "$n.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
    -sha256 -days "$DAYS" -extfile "$n.ext" -out "$n.pem" 2>/dev/null
  rm -f "$n.csr" "$n.ext"
  openssl verify -CAfile ca.pem "$n.pem" >/dev/null
  pw=$(openssl rand -hex 16)
  printf '%s' "$pw" > "$n.password"
  grep -v "^$n:" users.txt > users.txt.new || true
  printf '%s:%s\n' "$n" "$pw" >> users.txt.new
  mv users.txt.new users.txt
done
rm -f ca.srl
chmod 644 ./*.pem; chmod 600 ./*.key ./*.password users.txt
echo "certs in $(pwd): $(ls | tr '\n' ' ')"
