#!/usr/bin/env bash
# A DDS Security keystore for tests, in the layout of SROS2 (`ros2 security
# create_keystore` and `create_enclave`), made with openssl alone:
#
#   tests/interop/make_keystore.sh KEYSTORE ENCLAVE [ENCLAVE ...]
#
#   KEYSTORE/public/ca.cert.pem         one CA, for identities and permissions both,
#                                       (identity_ca.cert.pem, permissions_ca.cert.pem)
#   KEYSTORE/private/ca.key.pem
#   KEYSTORE/enclaves/governance.xml    and governance.p7s, signed by the CA
#   KEYSTORE/enclaves/ENCLAVE/          per enclave (e.g. /palpate):
#       cert.pem key.pem                its identity (CN=ENCLAVE) and key (EC P-256, PKCS#8)
#       permissions.xml permissions.p7s what it may publish and subscribe, signed
#       identity_ca.cert.pem permissions_ca.cert.pem governance.p7s  copies
#
# The governance is SROS2's default: no unauthenticated participants, join access
# control, discovery and liveliness encrypted, RTPS messages signed, every topic's
# data and metadata encrypted, read and write access controlled. The permissions
# grant each enclave every topic (`*`) of domains 0 to 230 (the range SROS2 writes; Cyclone DDS rejects 232) for ten years from
# yesterday. `palpate serve --security-enclave KEYSTORE/enclaves/palpate` (or
# ROS_SECURITY_ENABLE=true ROS_SECURITY_KEYSTORE=KEYSTORE
# ROS_SECURITY_ENCLAVE_OVERRIDE=/palpate) uses it. For anything but tests, make the
# keystore with SROS2, whose permissions follow a policy file topic by topic.
set -euo pipefail
ks=${1:?usage: make_keystore.sh KEYSTORE ENCLAVE [ENCLAVE ...]}
shift
[ $# -gt 0 ] || { echo "usage: make_keystore.sh KEYSTORE ENCLAVE [ENCLAVE ...]" >&2; exit 2; }
command -v openssl > /dev/null || { echo "make_keystore.sh: needs openssl" >&2; exit 2; }
mkdir -p "$ks/public" "$ks/private" "$ks/enclaves"
ks=$(cd "$ks" && pwd)
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2> /dev/null; }
# Valid from yesterday, so that a clock a little behind does not reject it.
from=$(date -u -d yesterday +%Y-%m-%dT%H:%M:%S)
until=$(date -u -d "yesterday + 10 years" +%Y-%m-%dT%H:%M:%S)

if [ ! -f "$ks/private/ca.key.pem" ]; then
  key "$ks/private/ca.key.pem"
  openssl req -new -x509 -sha256 -days 3650 -key "$ks/private/ca.key.pem" \
    -subj "/CN=palpate_test_ca" -out "$ks/public/ca.cert.pem"
fi
for n in identity_ca permissions_ca; do
  ln -sfn ca.cert.pem "$ks/public/$n.cert.pem"
  ln -sfn ca.key.pem "$ks/private/$n.key.pem"
done
sign() { # XML P7S
  openssl smime -sign -text -in "$1" -out "$2" \
    -signer "$ks/public/ca.cert.pem" -inkey "$ks/private/ca.key.pem"
}

# The domains both documents cover (SROS2's range; Cyclone DDS rejects 232).
domains="<id_range><min>0</min><max>230</max></id_range>"
cat > "$ks/enclaves/governance.xml" << EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        $domains
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
sign "$ks/enclaves/governance.xml" "$ks/enclaves/governance.p7s"

for e in "$@"; do
  case $e in /*) ;; *) e=/$e ;; esac
  d=$ks/enclaves$e
  mkdir -p "$d"
  key "$d/key.pem"
  openssl req -new -sha256 -key "$d/key.pem" -subj "/CN=${e//\//\\/}" -out "$d/req.csr"
  openssl x509 -req -sha256 -days 3650 -in "$d/req.csr" -CA "$ks/public/ca.cert.pem" \
    -CAkey "$ks/private/ca.key.pem" -set_serial "0x$(openssl rand -hex 8)" \
    -out "$d/cert.pem" 2> /dev/null
  rm "$d/req.csr"
  cat > "$d/permissions.xml" << EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$e">
      <subject_name>CN=$e</subject_name>
      <validity>
        <not_before>$from</not_before>
        <not_after>$until</not_after>
      </validity>
      <allow_rule>
        <domains>
          $domains
        </domains>
        <publish>
          <topics>
            <topic>*</topic>
          </topics>
        </publish>
        <subscribe>
          <topics>
            <topic>*</topic>
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  sign "$d/permissions.xml" "$d/permissions.p7s"
  cp "$ks/public/ca.cert.pem" "$d/identity_ca.cert.pem"
  cp "$ks/public/ca.cert.pem" "$d/permissions_ca.cert.pem"
  cp "$ks/enclaves/governance.p7s" "$d/governance.p7s"
done
