#include "stream_pump.hpp"

#include <pthread.h>

namespace nanomrac::gateway {

StreamPump::StreamPump(std::chrono::milliseconds tick) : tick_(tick), thread_([this] { run(); }) {
  pthread_setname_np(thread_.native_handle(), "gw-streams");
}

StreamPump::~StreamPump() {
  {
    std::lock_guard lk(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
  // What is left had its OnDone (the server has shut down) or never will: deleted either way.
  streams_.clear();
}

void StreamPump::add(std::unique_ptr<Pumped> s) {
  {
    std::lock_guard lk(mu_);
    streams_.push_back(std::move(s));
    streams_.back()->poll();  // the first message (e.g. a status) at once; under mu_: not deleted meanwhile
  }
  cv_.notify_all();
}

void StreamPump::every(std::chrono::milliseconds period, std::function<void()> job) {
  {
    std::lock_guard lk(mu_);
    periodic_.push_back({period, std::move(job), std::chrono::steady_clock::now()});
  }
  cv_.notify_all();
}

std::size_t StreamPump::streams() const {
  std::lock_guard lk(mu_);
  return streams_.size();
}

void StreamPump::run() {
  std::unique_lock lk(mu_);
  while (!stop_) {
    // Idle without streams and periodic jobs; otherwise every tick.
    if (streams_.empty() && periodic_.empty())
      cv_.wait(lk, [&] { return stop_ || !streams_.empty() || !periodic_.empty(); });
    else cv_.wait_for(lk, tick_, [&] { return stop_; });
    if (stop_) break;
    const auto now = std::chrono::steady_clock::now();
    for (auto& p : periodic_)
      if (now >= p.due) {
        p.job();
        p.due = now + p.period;
      }
    for (auto it = streams_.begin(); it != streams_.end();) {
      if ((*it)->done()) {
        it = streams_.erase(it);  // OnDone was its last act: nothing of gRPC's touches it now
        continue;
      }
      (*it)->poll();  // never blocks; under mu_, so add() and erase wait for it
      ++it;
    }
  }
}

}  // namespace nanomrac::gateway
