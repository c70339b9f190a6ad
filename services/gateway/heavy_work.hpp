#pragma once
// The gateway's heavy queries (design grid searches, design analyses) run here, not on the
// gRPC threads: `workers` threads at the lowest CPU priority Linux has (SCHED_IDLE: they run
// only on CPU time nothing else wants, so no viewer's query can slow the loop, the plant or
// the estimator on the same cores), with at most `max_waiting` queries queued behind them.
// A query beyond that is refused at once (the caller answers RESOURCE_EXHAUSTED), never
// queued without bound. The workers start with the first query (a gateway that answers no
// design query holds no thread for them). Not for RT threads.
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <future>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace nanomrac::gateway {

class HeavyWork {
 public:
  HeavyWork(std::size_t workers, std::size_t max_waiting);
  ~HeavyWork();
  HeavyWork(const HeavyWork&) = delete;
  HeavyWork& operator=(const HeavyWork&) = delete;

  /// Queues `job`; nullopt when `max_waiting` jobs already wait (the caller refuses). The
  /// future is ready when the job has run (its exception, if any, is in the future).
  std::optional<std::future<void>> submit(std::function<void()> job);
  /// How the workers' priority was lowered ("SCHED_IDLE", "nice 19", or why not).
  [[nodiscard]] const std::string& priority() const noexcept { return priority_; }
  [[nodiscard]] std::size_t workers() const noexcept { return workers_; }
  [[nodiscard]] std::size_t max_waiting() const noexcept { return max_waiting_; }

 private:
  void run();
  std::size_t workers_;
  std::size_t max_waiting_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::packaged_task<void()>> queue_;
  bool stop_ = false;
  std::string priority_;
  std::vector<std::thread> threads_;  // started by the first submit (under mu_)
};

}  // namespace nanomrac::gateway
