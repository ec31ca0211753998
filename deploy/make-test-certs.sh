#!/usr/bin/env bash
# Make a throw-away CA and a server certificate for trying TLS (never for production):
#   deploy/make-test-certs.sh DIR [NAME ...]
# writes DIR/ca.pem, DIR/server.pem and DIR/server.key; the certificate is valid for
# localhost, 127.0.0.1 and every NAME given (e.g. the compose service names).
set -euo pipefail
dir=${1:?usage: make-test-certs.sh DIR [NAME ...]}
shift
mkdir -p "$dir"
names="DNS:localhost,IP:127.0.0.1"
for name in "$@"; do names="$names,DNS:$name"; done
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 30 \
  -subj "/CN=grasp test CA" -keyout "$dir/ca.key" -out "$dir/ca.pem" 2>/dev/null
openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
  -subj "/CN=grasp" -keyout "$dir/server.key" -out "$dir/server.csr" 2>/dev/null
printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\n' "$names" > "$dir/server.ext"
openssl x509 -req -in "$dir/server.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
  -CAcreateserial -days 30 -extfile "$dir/server.ext" -out "$dir/server.pem" 2>/dev/null
rm -f "$dir/server.csr" "$dir/server.ext" "$dir/ca.srl"
echo "wrote $dir/ca.pem, $dir/server.pem, $dir/server.key (valid for $names)"
