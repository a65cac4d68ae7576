#!/usr/bin/env bash
# Keystore, enclaves and signed permissions of the uav-rompc graph for SROS2
# (docs/security.md), on a ROS 2 Jazzy installation whose Fast DDS has the security
# plugins (not the pip wheels):
#
#   docker/sros2/make_keystore.sh KEYSTORE_DIR
#
# then run every node with
#   ROS_SECURITY_KEYSTORE=KEYSTORE_DIR ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
#   ros2 run <pkg> <exe> --ros-args --enclave /uav_rompc/<node> ...
# (scripts/run_graph.sh passes --enclave /uav_rompc/<node> when ROS_SECURITY_ENABLE=true).
#
# `ros2 security create_keystore` writes the CA (identity and permissions, self-signed)
# and the default governance.xml, which this script replaces with ours (signed again):
# unauthenticated participants refused, discovery and liveliness protected, topic data
# signed (ENCRYPT for confidentiality: see governance.xml).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
KEYSTORE="${1:?usage: make_keystore.sh KEYSTORE_DIR}"
[ ! -e "$KEYSTORE" ] || { echo "make_keystore: $KEYSTORE exists; choose a new folder" >&2; exit 2; }
command -v ros2 >/dev/null || { echo "make_keystore: needs ros2 (a ROS 2 Jazzy installation)" >&2; exit 2; }

ros2 security create_keystore "$KEYSTORE"
# our governance instead of the default one, signed with the keystore's permissions CA
cp "$HERE/governance.xml" "$KEYSTORE/enclaves/governance.xml"
openssl smime -sign -text -in "$KEYSTORE/enclaves/governance.xml" \
    -out "$KEYSTORE/enclaves/governance.p7s" \
    -signer "$KEYSTORE/public/permissions_ca.cert.pem" \
    -inkey "$KEYSTORE/private/permissions_ca.key.pem"
# one enclave per node, with the permissions of policy.xml
ros2 security generate_artifacts -k "$KEYSTORE" -p "$HERE/policy.xml"
for node in plant estimator mpc controller recorder; do
    test -f "$KEYSTORE/enclaves/uav_rompc/$node/permissions.p7s" ||
        { echo "make_keystore: no permissions for enclave /uav_rompc/$node" >&2; exit 1; }
done
chmod -R go-rwx "$KEYSTORE/private" "$KEYSTORE/enclaves"
echo "make_keystore: keystore in $KEYSTORE (enclaves /uav_rompc/{plant,estimator,mpc,controller,recorder})"
