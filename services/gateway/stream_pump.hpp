#pragma once
// Server streams without a thread each (gRPC's callback API). A stream is a reactor
// (PumpedWriter) whose next message comes from a producer that never blocks: it answers
// with what is ready now. One pump thread asks every stream that has no write in flight for
// its next message every tick, and a stream whose write completed asks again at once, so
// that 64 live streams cost one thread, not 64 (the synchronous API holds a thread per call
// for the whole stream). The same thread runs the gateway's periodic polls (every()).
//
// Lifetime: the pump owns every stream it was given; gRPC calls OnDone once the stream has
// finished (after a cancel too), the stream marks itself done as its last act, and the pump
// deletes it on its own thread, where no poll of it can be running. The pump outlives the
// server's shutdown (it finishes the streams that shutdown cancels).
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <thread>

#include <grpcpp/grpcpp.h>

namespace nanomrac::gateway {

/// What a producer has now: nothing yet; a message to write; a last message (the stream then
/// finishes with OK); or no message and the stream finishes with the given status.
enum class Step { kNone, kWrite, kLast, kEnd };

/// The side of a stream that the pump sees.
class Pumped {
 public:
  virtual ~Pumped() = default;
  /// From the pump's thread: start the next write if one is ready (never blocks).
  virtual void poll() = 0;
  [[nodiscard]] bool done() const { return done_.load(std::memory_order_acquire); }

 protected:
  std::atomic<bool> done_{false};  // set as OnDone's last act: the pump may delete it then
};

class StreamPump {
 public:
  explicit StreamPump(std::chrono::milliseconds tick = std::chrono::milliseconds(5));
  /// Deletes the streams left (call after the server's Shutdown and Wait).
  ~StreamPump();
  StreamPump(const StreamPump&) = delete;
  StreamPump& operator=(const StreamPump&) = delete;
  /// Takes ownership; the stream is polled from now on.
  void add(std::unique_ptr<Pumped> s);
  /// `job` on the pump's thread about every `period` from now on (the gateway's status
  /// poll: StageLink::poll_once). Never blocking, like the streams.
  void every(std::chrono::milliseconds period, std::function<void()> job);
  /// Streams open (not yet deleted).
  [[nodiscard]] std::size_t streams() const;

 private:
  void run();
  std::chrono::milliseconds tick_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::list<std::unique_ptr<Pumped>> streams_;
  struct Periodic {
    std::chrono::milliseconds period;
    std::function<void()> job;
    std::chrono::steady_clock::time_point due;
  };
  std::list<Periodic> periodic_;
  bool stop_ = false;
  std::thread thread_;  // last: started when the rest is ready
};

/// A server stream of Msg fed by `produce(out, end)` (called under the stream's lock, never
/// concurrently; it fills `out` for kWrite / kLast, `end` for kEnd). The stream finishes
/// CANCELLED when the client cancels or goes away.
template <typename Msg>
class PumpedWriter final : public grpc::ServerWriteReactor<Msg>, public Pumped {
 public:
  using Producer = std::function<Step(Msg& out, grpc::Status& end)>;
  explicit PumpedWriter(Producer produce) : produce_(std::move(produce)) {}

  void poll() override {
    Step step = Step::kNone;
    {
      std::lock_guard lk(mu_);
      if (in_flight_ || finishing_) return;
      if (cancelled_) {
        finishing_ = true;
        end_ = grpc::Status(grpc::StatusCode::CANCELLED, "the client cancelled the stream");
        step = Step::kEnd;
      } else {
        msg_.Clear();
        step = produce_(msg_, end_);
        if (step == Step::kWrite) in_flight_ = true;
        if (step == Step::kLast || step == Step::kEnd) finishing_ = true;
      }
    }
    // Outside the lock: a completion may run on another thread at once (OnWriteDone takes
    // the lock); msg_ is not touched while a write is in flight.
    switch (step) {
      case Step::kNone: return;
      case Step::kWrite: this->StartWrite(&msg_); return;
      case Step::kLast: this->StartWriteAndFinish(&msg_, grpc::WriteOptions(), grpc::Status::OK); return;
      case Step::kEnd: this->Finish(end_); return;
    }
  }
  void OnWriteDone(bool ok) override {
    {
      std::lock_guard lk(mu_);
      in_flight_ = false;
      if (!ok) cancelled_ = true;  // the client went away
    }
    poll();  // the next message at once, not at the next tick
  }
  void OnCancel() override {
    std::lock_guard lk(mu_);
    cancelled_ = true;
  }
  void OnDone() override { done_.store(true, std::memory_order_release); }

 private:
  std::mutex mu_;
  Producer produce_;
  Msg msg_;
  grpc::Status end_;
  bool in_flight_ = false, finishing_ = false, cancelled_ = false;
};

/// A stream refused before it started (bad token, bad argument): finishes at once.
template <typename Msg>
class RefusedWriter final : public grpc::ServerWriteReactor<Msg> {
 public:
  explicit RefusedWriter(const grpc::Status& st) { this->Finish(st); }
  void OnDone() override { delete this; }
};

}  // namespace nanomrac::gateway
