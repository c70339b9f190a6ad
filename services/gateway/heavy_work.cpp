#include "heavy_work.hpp"

#include "rt/rt_bootstrap.hpp"

namespace nanomrac::gateway {

HeavyWork::HeavyWork(std::size_t workers, std::size_t max_waiting) : workers_(workers), max_waiting_(max_waiting) {
  // What the workers will get, found now on a short-lived thread (said in the gateway's log).
  std::thread([this] { priority_ = rt::lower_thread(); }).join();
}

HeavyWork::~HeavyWork() {
  {
    std::lock_guard lk(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& t : threads_) t.join();
}

std::optional<std::future<void>> HeavyWork::submit(std::function<void()> job) {
  std::packaged_task<void()> task(std::move(job));
  auto f = task.get_future();
  {
    std::lock_guard lk(mu_);
    if (queue_.size() >= max_waiting_) return std::nullopt;
    queue_.push_back(std::move(task));
    if (threads_.empty())
      for (std::size_t i = 0; i < workers_; ++i)
        threads_.emplace_back([this] {
          (void)rt::lower_thread();
          run();
        });
  }
  cv_.notify_one();
  return f;
}

void HeavyWork::run() {
  for (;;) {
    std::packaged_task<void()> task;
    {
      std::unique_lock lk(mu_);
      cv_.wait(lk, [&] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping, nothing left
      task = std::move(queue_.front());
      queue_.pop_front();
    }
    task();
  }
}

}  // namespace nanomrac::gateway
