#!/bin/sh
# Make a private certificate authority and one certificate per Strata identity for
# Zenoh mutual TLS (docs/security.md, "Turning on mTLS").
#
#   deploy/security/make-certs.sh OUTDIR [NAME...]
#
# NAME defaults to: hal controller vision recorder operator. Each certificate's subject
# common name is strata-NAME (what the hal's ACL matches in cert_common_names), it is
# valid for both ends of a link (serverAuth + clientAuth), and its subjectAltName is
# $STRATA_CERT_SAN (default IP:127.0.0.1,DNS:localhost): set it to the addresses the
# peers really connect to, for instance "DNS:robot.local,IP:192.168.1.20".
# Run it on a trusted machine, copy OUTDIR/ca.pem and only NAME.pem + NAME.key to the
# machine of NAME, and keep ca.key offline: whoever holds it can mint a controller.
set -eu

out=${1:?usage: make-certs.sh OUTDIR [NAME...]}
shift
[ $# -gt 0 ] || set -- hal controller vision recorder operator
san=${STRATA_CERT_SAN:-IP:127.0.0.1,DNS:localhost}
days=${STRATA_CERT_DAYS:-365}
command -v openssl >/dev/null || { echo "make-certs.sh: openssl not found" >&2; exit 1; }

mkdir -p "$out"
umask 077
if [ ! -f "$out/ca.key" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$out/ca.key" -out "$out/ca.pem" -days "$days" -subj "/CN=strata-ca" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi
ext="$out/.ext"
printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' "$san" > "$ext"
for name in "$@"; do
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$out/$name.key" -out "$out/$name.csr" -subj "/CN=strata-$name" 2>/dev/null
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
    -CAcreateserial -out "$out/$name.pem" -days "$days" -extfile "$ext" 2>/dev/null
  rm -f "$out/$name.csr"
  echo "$out/$name.pem (CN=strata-$name)"
done
rm -f "$ext"
