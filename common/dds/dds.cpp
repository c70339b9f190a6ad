#include "dds/dds.hpp"

#include <cerrno>
#include <cstdlib>
#include <mutex>
#include <set>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>

namespace nanomrac::dds {

int domain_id(int configured) {
  int d = configured;
  if (d < 0) {
    const char* env = std::getenv("NANOMRAC_DOMAIN");
    if (env && *env) {
      char* end = nullptr;
      errno = 0;
      const long v = std::strtol(env, &end, 10);
      if (*end != '\0' || errno != 0 || v < 0 || v > 232)
        throw std::invalid_argument(std::string("NANOMRAC_DOMAIN = '") + std::string(env).substr(0, 40) +
                                    "' is not an integer in [0, 232]");
      d = static_cast<int>(v);
    } else {
      d = 0;
    }
  }
  if (d < 0 || d > 232) throw std::invalid_argument("DDS domain id " + std::to_string(d) + " is out of range [0, 232]");
  return d;
}

std::string default_profiles_path() {
  if (const char* env = std::getenv("NANOMRAC_DDS_PROFILES"); env && *env) return env;
  return NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml";
}

void load_profiles(const std::string& path) {
  static std::mutex m;
  static std::set<std::string> loaded;
  std::lock_guard<std::mutex> lock(m);
  if (loaded.count(path)) return;
  if (fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(path) != ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("DDS: cannot load the QoS profiles file '" + path + "' (set NANOMRAC_DDS_PROFILES)");
  loaded.insert(path);
}

Participant::Participant(int domain, const std::string& name, const std::string& profile) : domain_(domain_id(domain)) {
  load_profiles();
  fdds::DomainParticipantQos qos = fdds::PARTICIPANT_QOS_DEFAULT;
  if (fdds::DomainParticipantFactory::get_instance()->get_participant_qos_from_profile(profile, qos) !=
      ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("DDS: the profiles file has no participant profile '" + profile + "'");
  qos.name(name);
  p_ = fdds::DomainParticipantFactory::get_instance()->create_participant(domain_, qos);
  if (!p_) throw std::runtime_error("DDS: cannot create participant '" + name + "' on domain " + std::to_string(domain_));
}

Participant::~Participant() {
  if (!p_) return;
  p_->delete_contained_entities();
  fdds::DomainParticipantFactory::get_instance()->delete_participant(p_);
}

std::string writer_id(const fdds::SampleInfo& info) {
  static const char* hex = "0123456789abcdef";
  std::string s;
  for (int i = 0; i < 16; ++i) {
    const auto b = static_cast<unsigned>(info.publication_handle.value[i]);
    s += hex[b >> 4];
    s += hex[b & 15];
    if (i == 11) s += '.';
  }
  return s;
}

std::string participant_of(const std::string& writer_id) { return writer_id.substr(0, 24); }

std::string Participant::id() const {
  static const char* hex = "0123456789abcdef";
  std::string s;
  for (auto b : p_->guid().guidPrefix.value) {
    s += hex[static_cast<unsigned>(b) >> 4];
    s += hex[static_cast<unsigned>(b) & 15];
  }
  return s;
}

fdds::Topic* Participant::topic(const std::string& name, fdds::TypeSupport type) {
  std::lock_guard lk(mu_);
  if (auto it = topics_.find(name); it != topics_.end()) return it->second;
  if (type.register_type(p_) != ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("DDS: cannot register type '" + type.get_type_name() + "'");
  fdds::Topic* t = p_->create_topic(name, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
  if (!t) throw std::runtime_error("DDS: cannot create topic '" + name + "'");
  topics_[name] = t;
  return t;
}

fdds::Publisher* Participant::publisher() {
  std::lock_guard lk(mu_);
  if (!pub_) pub_ = p_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  if (!pub_) throw std::runtime_error("DDS: cannot create a publisher");
  return pub_;
}

fdds::Subscriber* Participant::subscriber() {
  std::lock_guard lk(mu_);
  if (!sub_) sub_ = p_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  if (!sub_) throw std::runtime_error("DDS: cannot create a subscriber");
  return sub_;
}

}  // namespace nanomrac::dds
