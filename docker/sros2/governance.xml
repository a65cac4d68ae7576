<?xml version="1.0" encoding="UTF-8"?>
<!--
  DDS Security governance of the uav-rompc graph (OMG DDS Security 1.1, section 9.4.1.2).
  Domain 0..230: no unauthenticated participant joins; discovery, liveliness and the
  topic data of every topic are signed, so an outside writer is not matched and a
  message cannot be altered on the way. SIGN keeps the data readable to tools on the
  wire (tcpdump, Wireshark); ENCRYPT in data_protection_kind and
  metadata_protection_kind adds confidentiality, at the cost of AES-GCM per sample.
  docker/sros2/make_keystore.sh installs and signs it.
-->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id_range>
          <min>0</min>
          <max>230</max>
        </id_range>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>SIGN</discovery_protection_kind>
      <liveliness_protection_kind>SIGN</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>SIGN</metadata_protection_kind>
          <data_protection_kind>SIGN</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
