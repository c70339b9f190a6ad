<?xml version="1.0" encoding="UTF-8" ?>
<!-- nanomrac QoS profiles, selected by name in the services (common/dds). Each choice
     says why. Memory of the KEEP_ALL histories: docs/services.md ("Data plane"). -->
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
        <!-- Room for a burst of sample blocks while a reader catches up. -->
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
      <!-- The open domain (no DDS Security) is bound to loopback unless the network is asked
           for (NANOMRAC_DDS_OPEN=network): unicast sockets on 127.0.0.1 only, multicast
           discovery joined on lo only (docs/security.md, "What listens where"). -->
      <transport_descriptor>
        <transport_id>nanomrac_udp_loopback</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>nanomrac_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <!-- A killed peer is noticed within the lease (4 s, announced every second), not
         Fast DDS's default 20 s: a KEEP_ALL writer waits for a dead reader only that long. -->
    <participant profile_name="nanomrac_participant">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>4</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports><transport_id>nanomrac_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- The same, bound to loopback: the open domain's (see nanomrac_udp_loopback). -->
    <participant profile_name="nanomrac_participant_loopback">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>4</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports><transport_id>nanomrac_udp_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <participant profile_name="nanomrac_participant_shm_loopback">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>4</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports><transport_id>nanomrac_shm</transport_id><transport_id>nanomrac_udp_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- Fast DDS's discovery server (fast-discovery-server -x
         nanomrac_discovery_server@profiles.xml; its -i, -l and -p still apply): a backup
         server on UDPv4 only, with the services' lease. Its default transports include shared
         memory, whose segments in /dev/shm a killed server leaves behind (the multi-host
         test kills one). -->
    <participant profile_name="nanomrac_discovery_server">
      <rtps>
        <builtin>
          <discovery_config>
            <discoveryProtocol>BACKUP</discoveryProtocol>
            <leaseDuration><sec>4</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
        <userTransports><transport_id>nanomrac_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <!-- Fast DDS's default transports (shared memory + UDP): less jitter on the RT CPU and
         faster lockstep, at the risk above. Select with dds: {transport: shm}. -->
    <participant profile_name="nanomrac_participant_shm">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>4</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>

    <!-- Data: sample blocks, theta_c, estimates. Reliable and KEEP_ALL: every message
         reaches every reader that keeps up on average, also when it lags for seconds.
         Writer: a reader that does not acknowledge (its process stopped or starved, its
         network slow, or dead until its lease ends) fills the writer's history, and
         write() then waits up to max_blocking_time on the publishing thread (never the RT
         thread), which retries: that is the back-pressure; 1000 blocks = 5 s of samples
         at 40 kHz (measured: a reader stopped 5 s grew mrac-loop from 27 to 108 MB, about
         80 kB per unacknowledged block in Fast DDS 2.9). Reader: a reader acknowledges what reaches its
         history, taken or not, so an application that lags is absorbed here: 20000 blocks
         = 100 s of samples (allocated as they come, at most about 145 MB). The reader's
         limit must not be reached: Fast DDS 2.9 does not ask again for samples it
         rejected for a full KEEP_ALL history (seen here: the writer then waits forever).
         Volatile: a late joiner starts with the next message, nothing of a past run is
         replayed. -->
    <data_writer profile_name="data_writer">
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos><max_samples>1000</max_samples><max_instances>1</max_instances><max_samples_per_instance>1000</max_samples_per_instance><allocated_samples>64</allocated_samples></resourceLimitsQos>
      </topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>0</sec><nanosec>50000000</nanosec></max_blocking_time></reliability>
        <durability><kind>VOLATILE</kind></durability>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <!-- Repair lost fragments fast: a heartbeat every 20 ms instead of 3 s. -->
      <times><heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod><nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay></times>
    </data_writer>
    <data_reader profile_name="data_reader">
      <topic>
        <historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos><max_samples>20000</max_samples><max_instances>1</max_instances><max_samples_per_instance>20000</max_samples_per_instance><allocated_samples>64</allocated_samples></resourceLimitsQos>
      </topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
    </data_reader>

    <!-- Commands and replies: reliable, KEEP_ALL (no request is lost in a burst) and
         VOLATILE, so a restarted service never replays an old command. A client waits for
         its writer to match the services' readers before it sends. -->
    <data_writer profile_name="command_writer">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos><max_samples>256</max_samples><max_instances>1</max_instances><max_samples_per_instance>256</max_samples_per_instance><allocated_samples>8</allocated_samples></resourceLimitsQos></topic>
      <qos><reliability><kind>RELIABLE</kind><max_blocking_time><sec>1</sec></max_blocking_time></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod><nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay></times>
    </data_writer>
    <data_reader profile_name="command_reader">
      <topic><historyQos><kind>KEEP_ALL</kind></historyQos>
        <resourceLimitsQos><max_samples>256</max_samples><max_instances>1</max_instances><max_samples_per_instance>256</max_samples_per_instance><allocated_samples>8</allocated_samples></resourceLimitsQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
    </data_reader>

    <!-- State: the configuration in force, the run in progress, the loop's status: the
         last value matters, and a late joiner (a restarted estimator, a gateway) gets it
         at once. -->
    <data_writer profile_name="state_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <!-- Repair a lost one within 50 ms, not at the default 3 s heartbeat: a state or summary
           is one message with nothing after it to reveal its loss, and at 5 % loss the
           estimator across the link missed a 2 s run's announcement whole (Deploy.NetworkFaults).
           Heartbeats are sent only while a reader has not acknowledged (no cost when idle). -->
      <times><heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod><nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay></times>
    </data_writer>
    <!-- The reader keeps more than the last one: samples of writers that may not publish the
         topic are dropped when taken (common/dds/identity.hpp), and Fast DDS 2.9 cannot
         ignore a participant before its samples enter the history (ignore_participant is
         unsupported), so with depth 1 an insider's flood would replace the loop's state
         before the application sees it; at depth 64 it must send 64 between two takes. -->
    <data_reader profile_name="state_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
    </data_reader>
    <!-- Run summaries and run notes (the gateway's, nanomrac/run/notes): the last 16 kept, so a
         client (a recorder) that asks after the end still gets them. -->
    <data_writer profile_name="summary_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <!-- As state_writer: a lost one repaired within 50 ms. -->
      <times><heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod><nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay></times>
    </data_writer>
    <data_reader profile_name="summary_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
    </data_reader>

    <!-- The gateway's audit trail: reliable, nothing of it may be lost; TRANSIENT_LOCAL
         with the last 256 entries, so a recorder started after the gateway still gets what
         was done before it joined. -->
    <data_writer profile_name="audit_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>256</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <!-- As state_writer: a lost one repaired within 50 ms. -->
      <times><heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod><nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay></times>
    </data_writer>
    <data_reader profile_name="audit_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>256</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
    </data_reader>

    <!-- Lockstep DAQ (loop <-> plant): one sample in flight at a time. Best effort: a
         reliable writer doubles the round trip here (measured: lockstep real-time factor
         0.16 reliable, 0.29 best effort); reliability is the application's instead: the
         loop re-sends an unanswered command and the plant answers a repeated one again
         (idempotent by run id and sample index, services/loop/daq.hpp). -->
    <data_writer profile_name="daq_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="daq_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>16</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>

    <!-- Telemetry (plant truth, node status): best effort, only the newest matters. -->
    <data_writer profile_name="status_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="status_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>1</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>

    <!-- Waveform tables (up to 262 144 points: a 2 MB message, sent in fragments): reliable
         and transient-local, so that a service started after the upload still gets the tables
         a run names; the last 8 kept. Memory on demand (DYNAMIC), not 8 x 2 MB
         preallocated per endpoint. Synchronous publication (Fast DDS 2.9 fragments it in the
         writer's call; tested with the full 2 MB message): an asynchronous writer would add
         a thread of its own to the gateway, the only writer, for a rare upload. -->
    <data_writer profile_name="waveform_writer">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos></topic>
      <qos>
        <reliability><kind>RELIABLE</kind><max_blocking_time><sec>5</sec><nanosec>0</nanosec></max_blocking_time></reliability>
        <durability><kind>TRANSIENT_LOCAL</kind></durability>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <times><heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod><nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay></times>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="waveform_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>8</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
      <times><heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay></times>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_reader>

    <!-- The recorder's readers of state topics: reliable and transient-local like their
         writers (a recorder started late still gets the configuration and the run in
         force), with a deeper history than the writers' depth 1, so that states arriving
         while the recorder's listener is busy are all kept, not collapsed to the newest. -->
    <data_reader profile_name="record_state_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>TRANSIENT_LOCAL</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
    <!-- ... and of best-effort telemetry (node status, plant truth, lockstep DAQ): best
         effort as written (a reliable reader cannot match a best-effort writer), depth 64
         for the same reason. -->
    <data_reader profile_name="record_status_reader">
      <topic><historyQos><kind>KEEP_LAST</kind><depth>64</depth></historyQos></topic>
      <qos><reliability><kind>BEST_EFFORT</kind></reliability><durability><kind>VOLATILE</kind></durability><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
  </profiles>
</dds>
