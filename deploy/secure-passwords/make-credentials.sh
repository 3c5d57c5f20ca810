#!/bin/sh
# Make one random password per identity for deploy/secure-passwords/*.json5: DIR/dictionary
# for the router (one "user:password" line per identity) and DIR/<identity> for each node (its
# one line, passed with --zenoh-credentials). DIR (default deploy/secure-passwords/credentials,
# which git ignores) is readable by its owner only; never commit it.
# Usage: deploy/secure-passwords/make-credentials.sh [DIR]
# The router's TLS certificate comes from deploy/secure/make-certs.sh.
set -eu
DIR=${1:-deploy/secure-passwords/credentials}
mkdir -p "$DIR"
chmod 700 "$DIR"
cd "$DIR"
umask 077
: > dictionary
for id in plant left_arm right_arm posture scenario recorder; do
  # 24 random bytes as hex: no ':' or whitespace, which the dictionary format cannot hold
  password=$(od -An -tx1 -N24 /dev/urandom | tr -d ' \n')
  printf '%s:%s\n' "$id" "$password" > "$id"
  printf '%s:%s\n' "$id" "$password" >> dictionary
done
echo "credentials in $DIR: dictionary (the router's), plant, left_arm, right_arm, posture, scenario, recorder"
