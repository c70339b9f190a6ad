#pragma once
// A test's DDS domains, leased from the machine's registry (common/stack/registry.hpp) for
// the life of the test process: no other stack running at once — another test, a lab, a
// benchmark, whoever started it — is on them. One lease per key (a test that needs two
// domains asks for two keys); the same key gives the same domain for the whole process.
#include <map>
#include <mutex>

#include "stack/registry.hpp"

namespace nanomrac::testing {

inline int leased_domain(int key = 0) {
  static std::mutex m;
  static std::map<int, stack::DomainLease> leases;
  std::lock_guard<std::mutex> lock(m);
  auto it = leases.find(key);
  if (it == leases.end()) it = leases.emplace(key, stack::DomainLease::acquire()).first;
  return it->second.domain();
}

}  // namespace nanomrac::testing
