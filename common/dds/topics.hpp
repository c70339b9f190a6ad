#pragma once
// Topic names and the QoS profile each side uses (deploy/dds/profiles.xml): one table,
// so that every service, client and test reads and writes the same topic the same way.

namespace nanomrac::dds::topics {

struct Topic {
  const char* name;
  const char* writer_profile;
  const char* reader_profile;
};

inline constexpr Topic kSamples{"nanomrac/samples", "data_writer", "data_reader"};
inline constexpr Topic kThetaC{"nanomrac/theta_c", "data_writer", "data_reader"};
inline constexpr Topic kEstimates{"nanomrac/estimates", "data_writer", "data_reader"};
inline constexpr Topic kLoopStatus{"nanomrac/loop/status", "state_writer", "state_reader"};
inline constexpr Topic kNodeStatus{"nanomrac/node/status", "status_writer", "status_reader"};
inline constexpr Topic kConfig{"nanomrac/config", "state_writer", "state_reader"};
inline constexpr Topic kRun{"nanomrac/run", "state_writer", "state_reader"};
inline constexpr Topic kRunSummary{"nanomrac/run/summary", "summary_writer", "summary_reader"};
inline constexpr Topic kCommand{"nanomrac/command", "command_writer", "command_reader"};
inline constexpr Topic kCommandReply{"nanomrac/command/reply", "command_writer", "command_reader"};
inline constexpr Topic kDaqCommand{"nanomrac/daq/command", "daq_writer", "daq_reader"};
inline constexpr Topic kDaqSample{"nanomrac/daq/sample", "daq_writer", "daq_reader"};
inline constexpr Topic kAudit{"nanomrac/audit", "audit_writer", "audit_reader"};
inline constexpr Topic kPlantTruth{"nanomrac/plant/truth", "status_writer", "status_reader"};
inline constexpr Topic kRecorderStatus{"nanomrac/recorder/status", "state_writer", "state_reader"};

}  // namespace nanomrac::dds::topics
