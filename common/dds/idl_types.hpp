#pragma once
// The IDL's structs (idl/nanomrac.idl), listed once, and the fastddsgen PubSubType of each
// (PubSubOf<msg::T>::type = msg::TPubSubType): Writer<T> and Reader<T> (dds/dds.hpp) and the
// JSON codec (dds/json.cpp) take the type from here, so that no call site spells the pair.
// The lists are generated from the IDL (and checked against its text by the DdsJson tests).
#include "idl/nanomracPubSubTypes.h"

// NANOMRAC_IDL_STRUCTS(X): X(T) for each struct of the IDL, in IDL order, and
// NANOMRAC_IDL_FIELDS_T(F): F(member) for each member of T, generated from the IDL at build
// time (idl/idl_fields.py).
#include "idl/nanomrac_fields.h"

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
