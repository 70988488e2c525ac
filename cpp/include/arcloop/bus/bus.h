#pragma once
// The message bus between the daemon, the supervisor and the twin: publish/subscribe,
// query/queryable and liveliness on key expressions `arcloop/<cell>/...` (built by
// Keys, keys.h). Payloads are bytes: JSON text for low-rate messages, a binary header + pixels
// for frames. The Zenoh implementation (zenoh_bus.h) runs on an embedded CPython; a
// native binding can replace it behind this interface.
//
// Threading: every method may be called from any thread. Callbacks run on a dispatch
// thread owned by their declaration (one per declaration, in arrival order), never on
// the caller's thread and never while the bus holds an interpreter lock. None of this
// is real-time: the per-frame path hands data to the bus through its own buffers.
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace arcloop {

/// What a publication may do under congestion.
enum class Delivery {
  kReliable,    ///< block the publisher rather than drop (Zenoh CongestionControl.BLOCK)
  kBestEffort,  ///< drop under congestion (CongestionControl.DROP): camera frames, telemetry
};

/// One received publication (or liveliness change).
struct Sample {
  std::string key;      ///< the concrete key the sample was published on
  std::string payload;  ///< raw bytes
  bool is_delete{false};  ///< a DELETE sample; for liveliness: the token disappeared
};

/// A query received by a queryable.
struct Query {
  std::string key;         ///< the queried key expression
  std::string parameters;  ///< the selector's parameters (after '?'), possibly empty
  std::string payload;     ///< the query's payload, possibly empty
};

/// One reply to a Get.
struct Reply {
  bool ok{false};       ///< false: the queryable answered with an error
  std::string key;      ///< the replying key (empty for errors)
  std::string payload;  ///< reply bytes, or the error text when !ok
};

/// The answer of a QueryHandler. Throwing from a handler sends an error reply.
struct QueryAnswer {
  std::string payload;
};

using SampleCallback = std::function<void(const Sample&)>;
using QueryHandler = std::function<QueryAnswer(const Query&)>;

/// A declared entity (subscriber, queryable, liveliness token). Undeclared by
/// Undeclare() or by destruction; both are idempotent and safe after Bus::Close().
class Declaration {
 public:
  Declaration() = default;
  Declaration(const Declaration&) = delete;
  Declaration& operator=(const Declaration&) = delete;
  virtual ~Declaration() = default;
  /// Undeclares and, for callbacks, waits until no callback is running.
  virtual void Undeclare() = 0;
};

/// A declared publisher on one key.
class Publisher {
 public:
  Publisher() = default;
  Publisher(const Publisher&) = delete;
  Publisher& operator=(const Publisher&) = delete;
  virtual ~Publisher() = default;
  /// Publishes `payload`; false when the bus is closed or Zenoh refused it.
  virtual bool Put(const std::string& payload) = 0;
  virtual void Undeclare() = 0;
};

class Bus {
 public:
  Bus() = default;
  Bus(const Bus&) = delete;
  Bus& operator=(const Bus&) = delete;
  virtual ~Bus() = default;

  virtual std::unique_ptr<Publisher> DeclarePublisher(const std::string& key, Delivery delivery) = 0;
  /// One-off publication (declares nothing).
  virtual bool Put(const std::string& key, const std::string& payload, Delivery delivery) = 0;
  virtual std::unique_ptr<Declaration> Subscribe(const std::string& key_expr, SampleCallback callback) = 0;
  virtual std::unique_ptr<Declaration> DeclareQueryable(const std::string& key_expr, QueryHandler handler) = 0;
  /// Sends a query and collects the replies until all queryables answered or `timeout_s` (s).
  virtual std::vector<Reply> Get(const std::string& selector, const std::string& payload, double timeout_s) = 0;
  virtual std::unique_ptr<Declaration> DeclareLivelinessToken(const std::string& key) = 0;
  /// Liveliness changes on `key_expr`: a PUT sample when a token appears, DELETE when it
  /// goes; with `history`, tokens alive now are reported first.
  virtual std::unique_ptr<Declaration> SubscribeLiveliness(const std::string& key_expr, SampleCallback callback,
                                                           bool history) = 0;
  /// Undeclares everything still declared and closes the session. Idempotent.
  virtual void Close() = 0;
};

}  // namespace arcloop
