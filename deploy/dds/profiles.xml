<?xml version="1.0" encoding="UTF-8" ?>
<!-- nanomrac QoS profiles, selected by name in the services (common/dds). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <!-- UDPv4 only (loopback or the network), no shared-memory transport and no data
         sharing: Fast DDS 2.9's shared-memory paths can abort a process when a peer is
         killed (fixed upstream in later versions), and the loop must survive a killed
         estimator or plant. -->
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>nanomrac_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="nanomrac_participant">
      <rtps>
        <userTransports><transport_id>nanomrac_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- Fast DDS's default transports (shared memory + UDP): less jitter on the RT CPU and
         faster lockstep, at the risk above. Select with dds: {transport: shm}. -->
    <participant profile_name="nanomrac_participant_shm">
      <rtps/>
    </participant>

    <!-- Sample blocks: reliable, a deep history so the estimator and the recorder can
         lag by ~0.3 s (64 blocks x 5 ms) without losing data. -->
    <data_writer profile_name="samples_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="samples_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>

    <!-- The last theta_c, configuration and commands: a late joiner (a restarted loop,
         the gateway) gets the last value at once. -->
    <data_writer profile_name="state_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="state_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>

    <!-- theta_c: every one matters in lockstep (the loop applies each at its valid_from),
         and a late joiner gets the recent ones. -->
    <data_writer profile_name="theta_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="theta_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>

    <!-- Lockstep DAQ (loop <-> plant): reliable, every sample matters. -->
    <data_writer profile_name="daq_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="daq_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>

    <!-- Status and telemetry: best effort, only the newest matters. -->
    <data_writer profile_name="status_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="status_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
  </profiles>
</dds>
