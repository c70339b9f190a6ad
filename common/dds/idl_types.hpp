#pragma once
// The IDL's structs (idl/nanomrac.idl), listed once, and the fastddsgen PubSubType of each
// (PubSubOf<msg::T>::type = msg::TPubSubType): Writer<T> and Reader<T> (dds/dds.hpp) and the
// JSON codec (dds/json.cpp) take the type from here, so that no call site spells the pair.
// The list is checked against the IDL's text (DdsJson tests).
#include "idl/nanomracPubSubTypes.h"

// X(T) for each struct of the IDL, in IDL order.
#define NANOMRAC_IDL_STRUCTS(X)                                                                            \
  X(SampleBlock) X(ControllerParams) X(Estimates) X(LoopStatus) X(NodeStatus) X(DaqCommand) X(DaqSample) \
  X(PlantTruth) X(DesignSettings) X(EstimatorSettings) X(TwinSettings) X(LoopSettings) X(Configuration)  \
  X(RunSpec) X(RunInfo) X(RunSummary) X(Command) X(CommandReply) X(AuditEntry) X(RecorderStatus)

namespace nanomrac::dds {

template <typename T>
struct PubSubOf;
#define NANOMRAC_PUBSUB_OF(T)           \
  template <>                           \
  struct PubSubOf<msg::T> {             \
    using type = msg::T##PubSubType;    \
    static constexpr const char* name = #T; \
  };
NANOMRAC_IDL_STRUCTS(NANOMRAC_PUBSUB_OF)
#undef NANOMRAC_PUBSUB_OF

}  // namespace nanomrac::dds
