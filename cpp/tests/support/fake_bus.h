#pragma once
// Test support: an in-memory arcloop::Bus (bus.h) for unit tests of what sits on the bus, without
// Zenoh or Python. Every publication (Put and declared publishers) is recorded; Get() and Query()
// call the matching queryable's handler; subscribers receive Puts on matching keys. Unlike the Zenoh
// bus, callbacks and handlers run synchronously on the caller's thread. Key expressions match chunk
// by chunk, '*' one chunk, '**' any number. Thread-safe. Not for production code.
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "arcloop/bus/bus.h"

namespace arcloop::testing {

/// Whether the concrete key `key` matches the key expression `expr`.
inline bool KeyMatches(const std::string& expr, const std::string& key) {
  auto chunks = [](const std::string& s) {
    std::vector<std::string> out;
    size_t start = 0;
    for (size_t i = 0; i <= s.size(); ++i) {
      if (i == s.size() || s[i] == '/') {
        out.push_back(s.substr(start, i - start));
        start = i + 1;
      }
    }
    return out;
  };
  const std::vector<std::string> e = chunks(expr), k = chunks(key);
  // match(i, j): e[i..] matches k[j..].
  std::vector<std::vector<int>> memo(e.size() + 1, std::vector<int>(k.size() + 1, -1));
  auto match = [&](auto&& self, size_t i, size_t j) -> bool {
    if (memo[i][j] >= 0) return memo[i][j];
    bool r;
    if (i == e.size()) r = j == k.size();
    else if (e[i] == "**") r = self(self, i + 1, j) || (j < k.size() && self(self, i, j + 1));
    else r = j < k.size() && (e[i] == "*" || e[i] == k[j]) && self(self, i + 1, j + 1);
    memo[i][j] = r;
    return r;
  };
  return match(match, 0, 0);
}

class FakeBus : public Bus {
 public:
  /// One recorded publication.
  struct Publication {
    std::string key;
    std::string payload;
    Delivery delivery;
  };

  std::unique_ptr<Publisher> DeclarePublisher(const std::string& key, Delivery delivery) override {
    return std::make_unique<FakePublisher>(this, key, delivery);
  }
  bool Put(const std::string& key, const std::string& payload, Delivery delivery) override {
    std::vector<std::shared_ptr<Entry>> subscribers;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closed_) return false;
      publications_.push_back({key, payload, delivery});
      for (const auto& s : subscribers_)
        if (s->active && KeyMatches(s->expr, key)) subscribers.push_back(s);
    }
    cv_.notify_all();
    for (const auto& s : subscribers) s->on_sample(Sample{key, payload, false});
    return true;
  }
  std::unique_ptr<Declaration> Subscribe(const std::string& key_expr, SampleCallback callback) override {
    auto e = std::make_shared<Entry>();
    e->expr = key_expr;
    e->on_sample = std::move(callback);
    std::lock_guard<std::mutex> lock(mu_);
    subscribers_.push_back(e);
    return std::make_unique<FakeDeclaration>(e);
  }
  std::unique_ptr<Declaration> DeclareQueryable(const std::string& key_expr, QueryHandler handler) override {
    auto e = std::make_shared<Entry>();
    e->expr = key_expr;
    e->on_query = std::move(handler);
    std::lock_guard<std::mutex> lock(mu_);
    queryables_.push_back(e);
    return std::make_unique<FakeDeclaration>(e);
  }
  std::vector<Reply> Get(const std::string& selector, const std::string& payload, double /*timeout_s*/) override {
    const size_t q = selector.find('?');
    const std::string key = selector.substr(0, q);
    const std::string parameters = q == std::string::npos ? "" : selector.substr(q + 1);
    std::vector<std::shared_ptr<Entry>> targets;
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (const auto& e : queryables_)
        if (e->active && KeyMatches(e->expr, key)) targets.push_back(e);
    }
    std::vector<Reply> replies;
    for (const auto& e : targets) {
      try {
        replies.push_back(Reply{true, key, e->on_query(Query{key, parameters, payload}).payload});
      } catch (const std::exception& ex) {
        replies.push_back(Reply{false, "", ex.what()});
      }
    }
    return replies;
  }
  std::unique_ptr<Declaration> DeclareLivelinessToken(const std::string& key) override {
    auto e = std::make_shared<Entry>();
    e->expr = key;
    std::lock_guard<std::mutex> lock(mu_);
    tokens_.push_back(e);
    return std::make_unique<FakeDeclaration>(e);
  }
  std::unique_ptr<Declaration> SubscribeLiveliness(const std::string& key_expr, SampleCallback callback,
                                                   bool /*history*/) override {
    // Liveliness changes are not simulated: the subscription is recorded and never called.
    return Subscribe("@liveliness/" + key_expr, std::move(callback));
  }
  void Close() override {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
  }

  // ---- for the test ----

  /// Every publication on keys matching `key_expr`, in order.
  std::vector<Publication> Published(const std::string& key_expr) const {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<Publication> out;
    for (const auto& p : publications_)
      if (KeyMatches(key_expr, p.key)) out.push_back(p);
    return out;
  }
  /// The first publication on a key matching `key_expr`, waiting up to timeout_s (s) for it.
  std::optional<Publication> WaitFor(const std::string& key_expr, double timeout_s) const {
    std::unique_lock<std::mutex> lock(mu_);
    std::optional<Publication> found;
    cv_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
      for (const auto& p : publications_)
        if (KeyMatches(key_expr, p.key)) {
          found = p;
          return true;
        }
      return false;
    });
    return found;
  }
  /// Whether a queryable, subscriber or token is declared (and not undeclared) on exactly `key_expr`.
  bool Declared(const std::string& key_expr) const {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto* list : {&subscribers_, &queryables_, &tokens_})
      for (const auto& e : *list)
        if (e->active && e->expr == key_expr) return true;
    return false;
  }

 private:
  struct Entry {
    std::string expr;
    SampleCallback on_sample;
    QueryHandler on_query;
    std::atomic<bool> active{true};
  };
  class FakeDeclaration : public Declaration {
   public:
    explicit FakeDeclaration(std::shared_ptr<Entry> e) : entry_(std::move(e)) {}
    ~FakeDeclaration() override { Undeclare(); }
    void Undeclare() override { entry_->active = false; }

   private:
    std::shared_ptr<Entry> entry_;
  };
  class FakePublisher : public Publisher {
   public:
    FakePublisher(FakeBus* bus, std::string key, Delivery delivery)
        : bus_(bus), key_(std::move(key)), delivery_(delivery) {}
    bool Put(const std::string& payload) override { return !undeclared_ && bus_->Put(key_, payload, delivery_); }
    void Undeclare() override { undeclared_ = true; }

   private:
    FakeBus* bus_;
    std::string key_;
    Delivery delivery_;
    std::atomic<bool> undeclared_{false};
  };

  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
  bool closed_{false};
  std::vector<Publication> publications_;
  std::vector<std::shared_ptr<Entry>> subscribers_, queryables_, tokens_;
};

}  // namespace arcloop::testing
