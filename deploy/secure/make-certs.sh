#!/bin/sh
# Make a test CA, the router's certificate and one client certificate per identity (its CN),
# for deploy/secure/*.json5. Private keys stay in DIR (default deploy/secure/certs, which git
# ignores); never commit them. Usage: deploy/secure/make-certs.sh [DIR] [ROUTER_NAME]
set -eu
DIR=${1:-deploy/secure/certs}
ROUTER=${2:-localhost}          # the name clients connect to: tls/localhost:7448
mkdir -p "$DIR"
cd "$DIR"
umask 077
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 365 \
  -subj "/CN=musclenet test CA" -keyout ca-key.pem -out ca.pem 2>/dev/null
sign() {  # sign NAME CN EXT
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -subj "/CN=$2" \
    -keyout "$1-key.pem" -out "$1.csr" 2>/dev/null
  printf '%s\n' "$3" > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days 365 \
    -extfile "$1.ext" -out "$1.pem" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
sign router "$ROUTER" "subjectAltName=DNS:$ROUTER,DNS:localhost,IP:127.0.0.1
extendedKeyUsage=serverAuth"
for id in plant left_arm right_arm posture scenario recorder; do
  sign "$id" "$id" "subjectAltName=DNS:$id
extendedKeyUsage=clientAuth"
done
chmod 644 ./*.pem
chmod 600 ./*-key.pem
echo "certificates in $DIR: ca.pem, router.pem, plant.pem, left_arm.pem, right_arm.pem, posture.pem, scenario.pem, recorder.pem (+ *-key.pem)"
