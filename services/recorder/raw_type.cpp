#include "raw_type.hpp"

#include <cstring>

namespace nanomrac::services {

RawType::RawType(const std::string& name, std::uint32_t max_size) {
  setName(name.c_str());
  m_typeSize = max_size;
  m_isGetKeyDefined = false;
}

bool RawType::serialize(void* data, eprosima::fastrtps::rtps::SerializedPayload_t* payload) {
  const auto& s = *static_cast<RawSample*>(data);
  if (s.bytes.size() < 4 || s.bytes.size() > payload->max_size) return false;
  std::memcpy(payload->data, s.bytes.data(), s.bytes.size());
  payload->length = static_cast<std::uint32_t>(s.bytes.size());
  // The encapsulation's second byte: 0 big-endian, 1 little-endian (CDR_BE / CDR_LE).
  payload->encapsulation = s.bytes[1] == 0 ? CDR_BE : CDR_LE;
  return true;
}

bool RawType::deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) {
  auto& s = *static_cast<RawSample*>(data);
  s.bytes.assign(payload->data, payload->data + payload->length);
  return true;
}

std::function<std::uint32_t()> RawType::getSerializedSizeProvider(void* data) {
  return [data] { return static_cast<std::uint32_t>(static_cast<RawSample*>(data)->bytes.size()); };
}

void* RawType::createData() { return new RawSample(); }
void RawType::deleteData(void* data) { delete static_cast<RawSample*>(data); }
bool RawType::getKey(void*, eprosima::fastrtps::rtps::InstanceHandle_t*, bool) { return false; }

}  // namespace nanomrac::services
