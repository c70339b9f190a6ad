#pragma once
// The topic registry: each topic's name, IDL type, QoS profiles (deploy/dds/profiles.xml),
// kind, publishers and subscribers, and the identities — all from common/dds/topics.def, the
// one declaration that the permissions documents (deploy/make_dds_pki.sh), the recorder's
// channels and the JSON codec derive from too. Every service, client and test reads and
// writes a topic the same way, and every reader takes a topic only from its publishers
// (dds/identity.hpp).

namespace nanomrac::dds::topics {

enum class Kind { kData, kState, kStatus, kControl, kDaq };

struct Topic {
  const char* name;             // nanomrac/...
  const char* writer_profile;
  const char* reader_profile;
  const char* publishers;       // space-separated identities (dds::kIdentities)
  const char* subscribers;      // besides the identities that read every topic
  const char* type;             // the IDL struct (msg::<type>)
  Kind kind;
  const char* recorder_profile; // the recorder's reader profile for it
};

namespace detail {
constexpr bool same(const char* a, const char* b) { return *a == *b && (*a == '\0' || same(a + 1, b + 1)); }
constexpr Kind kind_of(const char* k) {
  return same(k, "data")     ? Kind::kData
         : same(k, "state")  ? Kind::kState
         : same(k, "status") ? Kind::kStatus
         : same(k, "daq")    ? Kind::kDaq
         : same(k, "control") ? Kind::kControl
                              : throw "topics.def: unknown kind";
}
}  // namespace detail

#define NANOMRAC_IDENTITY(name, reads_all)
#define NANOMRAC_TOPIC(id, name, type, qos, kind, pubs, subs, rec)                                            \
  inline constexpr Topic id{"nanomrac/" name, #qos "_writer", #qos "_reader", pubs, subs, #type,            \
                            detail::kind_of(#kind), #rec};
#include "dds/topics.def"
#undef NANOMRAC_TOPIC

/// Every topic, in the registry's order (for the tables derived from it).
#define NANOMRAC_TOPIC(id, ...) id,
inline constexpr Topic kAll[] = {
#include "dds/topics.def"
};
#undef NANOMRAC_TOPIC
#undef NANOMRAC_IDENTITY

}  // namespace nanomrac::dds::topics
