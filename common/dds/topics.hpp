#pragma once
// Topic names, the QoS profile each side uses (deploy/dds/profiles.xml) and the identities
// that may publish each (deploy/make_dds_pki.sh grants the same; tests check the two
// agree): one table, so that every service, client and test reads and writes the same
// topic the same way, and every reader takes a topic only from its publishers
// (dds/identity.hpp).

namespace nanomrac::dds::topics {

struct Topic {
  const char* name;
  const char* writer_profile;
  const char* reader_profile;
  const char* publishers;  // space-separated identities (dds::kIdentities)
};

inline constexpr Topic kSamples{"nanomrac/samples", "data_writer", "data_reader", "loop"};
inline constexpr Topic kThetaC{"nanomrac/theta_c", "data_writer", "data_reader", "estimator"};
inline constexpr Topic kEstimates{"nanomrac/estimates", "data_writer", "data_reader", "estimator"};
inline constexpr Topic kLoopStatus{"nanomrac/loop/status", "state_writer", "state_reader", "loop"};
inline constexpr Topic kNodeStatus{"nanomrac/node/status", "status_writer", "status_reader", "estimator plant"};
inline constexpr Topic kConfig{"nanomrac/config", "state_writer", "state_reader", "loop"};
inline constexpr Topic kRun{"nanomrac/run", "state_writer", "state_reader", "loop"};
inline constexpr Topic kRunSummary{"nanomrac/run/summary", "summary_writer", "summary_reader", "loop"};
inline constexpr Topic kCommand{"nanomrac/command", "command_writer", "command_reader", "gateway launcher test"};
inline constexpr Topic kCommandReply{"nanomrac/command/reply", "command_writer", "command_reader",
                                     "loop estimator plant recorder"};
inline constexpr Topic kDaqCommand{"nanomrac/daq/command", "daq_writer", "daq_reader", "loop"};
inline constexpr Topic kDaqSample{"nanomrac/daq/sample", "daq_writer", "daq_reader", "plant"};
inline constexpr Topic kAudit{"nanomrac/audit", "audit_writer", "audit_reader", "gateway"};
inline constexpr Topic kPlantTruth{"nanomrac/plant/truth", "status_writer", "status_reader", "plant"};
inline constexpr Topic kRecorderStatus{"nanomrac/recorder/status", "state_writer", "state_reader", "recorder"};

/// Every topic, for tables derived from this one (the recorder, the permissions' test).
inline constexpr Topic kAll[] = {kSamples, kThetaC,  kEstimates,  kLoopStatus, kNodeStatus,
                                 kConfig,  kRun,     kRunSummary, kCommand,    kCommandReply,
                                 kDaqCommand, kDaqSample, kAudit, kPlantTruth, kRecorderStatus};

}  // namespace nanomrac::dds::topics
