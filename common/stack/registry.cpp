#include "stack/registry.hpp"

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <utility>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

namespace nanomrac::stack {

namespace {
std::string lock_file(int domain) { return lock_dir() + "/domain-" + std::to_string(domain) + ".lock"; }

// Opens (creating) the lock file of `domain`; -1 with errno on failure.
int open_lock(int domain) {
  return ::open(lock_file(domain).c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0666);
}
}  // namespace

std::string lock_dir() {
  const char* env = std::getenv("NANOMRAC_LOCK_DIR");
  std::string dir = env && *env ? env : "/tmp/nanomrac-locks";
  if (::mkdir(dir.c_str(), 01777) == 0) (void)::chmod(dir.c_str(), 01777);  // umask would narrow it
  return dir;
}

DomainLease DomainLease::acquire(int first, int last) {
  if (first < kFirstDomain || last > kLastDomain || first > last)
    throw std::invalid_argument("domain range [" + std::to_string(first) + ", " + std::to_string(last) +
                                "] is not within the pool [" + std::to_string(kFirstDomain) + ", " +
                                std::to_string(kLastDomain) + "]");
  const int n = last - first + 1;
  const int start = static_cast<int>(static_cast<unsigned>(::getpid()) * 7u % static_cast<unsigned>(n));
  std::string why;
  for (int i = 0; i < n; ++i) {
    const int d = first + (start + i) % n;
    const int fd = open_lock(d);
    if (fd < 0) {
      why = lock_file(d) + ": " + std::strerror(errno);
      continue;
    }
    if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return DomainLease(d, fd);
    ::close(fd);
  }
  throw std::runtime_error("no free DDS domain in [" + std::to_string(first) + ", " + std::to_string(last) +
                           "]: every one is leased by a running stack (locks in " + lock_dir() + ")" +
                           (why.empty() ? "" : "; " + why));
}

bool DomainLease::held(int domain) {
  const int fd = open_lock(domain);
  if (fd < 0) return false;
  const bool busy = ::flock(fd, LOCK_EX | LOCK_NB) != 0;
  ::close(fd);  // releases the probe's own lock, if it got one
  return busy;
}

DomainLease::DomainLease(DomainLease&& o) noexcept : domain_(std::exchange(o.domain_, -1)), fd_(std::exchange(o.fd_, -1)) {}

DomainLease& DomainLease::operator=(DomainLease&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    domain_ = std::exchange(o.domain_, -1);
    fd_ = std::exchange(o.fd_, -1);
  }
  return *this;
}

DomainLease::~DomainLease() {
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace nanomrac::stack
