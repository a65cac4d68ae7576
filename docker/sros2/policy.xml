<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy of the uav-rompc node graph (docs/security.md).

  One enclave per node; each may publish and subscribe exactly the topics of
  msgs_util.topics (READERS, WRITERS), nothing else. `ros2 security generate_artifacts
  -k KEYSTORE -p policy.xml` (docker/sros2/make_keystore.sh) turns it into the signed
  permissions.p7s of every enclave. Topic names are relative to the namespace the graph
  runs in; this file is for the default namespace (`/`). The ROS 2 parameter and
  type-description services of every node and the `/rosout` and
  `/parameter_events` topics are allowed as in the SROS2 examples (rclpy creates them).

  Schema: https://github.com/ros2/sros2/blob/jazzy/sros2/sros2/policy/schemas/policy.xsd
-->
<policy version="0.2.0"
  xmlns:xi="http://www.w3.org/2003/XInclude">
  <enclaves>
    <enclave path="/uav_rompc/plant">
      <profiles>
        <profile ns="/" node="plant">
          <topics publish="ALLOW">
            <topic>measurement</topic>
            <topic>ground_truth</topic>
            <topic>applied_command</topic>
            <topic>clock</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
            <topic>diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/uav_rompc/estimator">
      <profiles>
        <profile ns="/" node="estimator">
          <topics publish="ALLOW">
            <topic>estimate</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>measurement</topic>
            <topic>applied_command</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/uav_rompc/mpc">
      <profiles>
        <profile ns="/" node="mpc">
          <topics publish="ALLOW">
            <topic>plan</topic>
            <topic>nominal_input</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>nominal_state</topic>
            <topic>clock</topic>
            <topic>diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/uav_rompc/controller">
      <profiles>
        <profile ns="/" node="controller">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>nominal_state</topic>
            <topic>diagnostics</topic>
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>estimate</topic>
            <topic>nominal_input</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/uav_rompc/recorder">
      <profiles>
        <profile ns="/" node="recorder">
          <topics publish="ALLOW">
            <topic>rosout</topic>
            <topic>parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>measurement</topic>
            <topic>ground_truth</topic>
            <topic>command</topic>
            <topic>applied_command</topic>
            <topic>estimate</topic>
            <topic>plan</topic>
            <topic>nominal_input</topic>
            <topic>nominal_state</topic>
            <topic>diagnostics</topic>
            <topic>clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
