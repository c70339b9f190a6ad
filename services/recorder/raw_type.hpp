#pragma once
// A Fast DDS type that keeps a message's serialised payload as it came off the wire
// (encapsulation header + CDR, exactly the bytes the writer's generated PubSubType made):
// the recorder stores those bytes in MCAP without decoding and re-encoding them. It has
// the IDL type's name and maximum size, so it matches that type's writers and readers
// (the project's types carry no TypeObject: Fast DDS 2.9 matches them by name). Writing a
// RawSample publishes its bytes unchanged. Not for RT threads.
#include <cstdint>
#include <string>
#include <vector>

#include <fastdds/dds/topic/TopicDataType.hpp>

namespace nanomrac::services {

struct RawSample {
  std::vector<std::uint8_t> bytes;
};

class RawType : public eprosima::fastdds::dds::TopicDataType {
 public:
  /// name: the IDL type ("nanomrac::msg::SampleBlock"); max_size: its generated
  /// PubSubType's m_typeSize (the largest serialised payload, encapsulation included).
  RawType(const std::string& name, std::uint32_t max_size);
  bool serialize(void* data, eprosima::fastrtps::rtps::SerializedPayload_t* payload) override;
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override;
  std::function<std::uint32_t()> getSerializedSizeProvider(void* data) override;
  void* createData() override;
  void deleteData(void* data) override;
  bool getKey(void* data, eprosima::fastrtps::rtps::InstanceHandle_t* handle, bool force_md5) override;
};

}  // namespace nanomrac::services
