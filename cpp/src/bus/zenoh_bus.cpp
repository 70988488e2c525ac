// Zenoh through the embedded CPython (docs/protocol.md). Rules kept here:
//  - the GIL is held only around calls into zenoh; C++ callbacks run without it;
//  - receivers use channel handlers: a worker thread blocks in handler.recv(), which
//    releases the GIL while waiting and raises once the entity is undeclared;
//  - a query object is dropped right after its reply (the reply is final only then);
//  - Close() undeclares every entity and drops every Python reference before the
//    interpreter can be finalised.
#include "arcloop/bus/zenoh_bus.h"

#include <pybind11/embed.h>
#include <pybind11/stl.h>

#include <atomic>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <utility>

#include "arcloop/bus/embedded_python.h"

namespace py = pybind11;

namespace arcloop {
namespace {

std::string ToBytes(const py::handle& zbytes) {
  if (zbytes.is_none()) return {};
  return zbytes.attr("to_bytes")().cast<std::string>();
}

class Entity {
 public:
  Entity() = default;
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;
  virtual ~Entity() = default;
  virtual void Undeclare() = 0;
};

struct SessionState {
  std::mutex mu;
  bool closed{false};
  py::object session;  // zenoh.Session; touched only with the GIL
  py::object zenoh;    // the zenoh module
  std::vector<std::weak_ptr<Entity>> entities;

  void Track(const std::shared_ptr<Entity>& e) {
    std::lock_guard<std::mutex> lock(mu);
    // Forget entities already gone, so a long-lived bus does not grow this list.
    std::vector<std::weak_ptr<Entity>> live;
    live.reserve(entities.size() + 1);
    for (auto& w : entities)
      if (!w.expired()) live.push_back(w);
    live.push_back(e);
    entities.swap(live);
  }
  bool IsClosed() {
    std::lock_guard<std::mutex> lock(mu);
    return closed;
  }
};

// A subscriber, liveliness subscriber or queryable with its channel and worker thread.
class Receiver : public Entity {
 public:
  enum class Kind { kSamples, kQueries };

  Receiver(Kind kind, py::object entity, SampleCallback on_sample, QueryHandler on_query, py::object delete_kind)
      : kind_(kind),
        entity_(std::move(entity)),
        on_sample_(std::move(on_sample)),
        on_query_(std::move(on_query)),
        delete_kind_(std::move(delete_kind)) {
    handler_ = entity_.attr("handler");
  }
  ~Receiver() override { Undeclare(); }

  void Start() { worker_ = std::thread([this] { Run(); }); }

  void Undeclare() override {
    std::lock_guard<std::mutex> lock(undeclare_mu_);
    if (undeclared_) return;
    undeclared_ = true;
    {
      py::gil_scoped_acquire gil;
      try {
        entity_.attr("undeclare")();
      } catch (py::error_already_set&) {
        // Already undeclared by the session closing: nothing left to do.
      }
    }
    if (worker_.joinable()) {
      if (worker_.get_id() == std::this_thread::get_id()) worker_.detach();  // undeclared from its own callback
      else worker_.join();
    }
    py::gil_scoped_acquire gil;
    entity_ = py::object();
    handler_ = py::object();
    delete_kind_ = py::object();
  }

 private:
  void Run() {
    for (;;) {
      if (kind_ == Kind::kSamples) {
        Sample sample;
        {
          py::gil_scoped_acquire gil;
          try {
            py::object item = handler_.attr("recv")();  // releases the GIL while waiting
            sample.key = py::str(item.attr("key_expr")).cast<std::string>();
            sample.payload = ToBytes(item.attr("payload"));
            sample.is_delete = py::object(item.attr("kind")).equal(delete_kind_);
          } catch (py::error_already_set&) {
            return;  // channel closed: undeclared
          }
        }
        try {
          on_sample_(sample);
        } catch (const std::exception&) {
          // A callback's failure must not kill the receiver; the callback owns its errors.
        }
      } else {
        py::object item;
        Query query;
        {
          py::gil_scoped_acquire gil;
          try {
            item = handler_.attr("recv")();
            query.key = py::str(item.attr("key_expr")).cast<std::string>();
            query.parameters = py::str(item.attr("parameters")).cast<std::string>();
            query.payload = ToBytes(item.attr("payload"));
          } catch (py::error_already_set&) {
            item = py::object();
            return;
          }
        }
        bool ok = true;
        std::string answer;
        try {
          answer = on_query_(query).payload;
        } catch (const std::exception& e) {
          ok = false;
          answer = e.what();
        }
        py::gil_scoped_acquire gil;
        try {
          if (ok) item.attr("reply")(item.attr("key_expr"), py::bytes(answer));
          else item.attr("reply_err")(py::bytes(answer));
        } catch (py::error_already_set&) {
          // The querier went away; nothing to answer.
        }
        item = py::object();  // the reply is final when the query is dropped
      }
    }
  }

  Kind kind_;
  py::object entity_;
  py::object handler_;
  SampleCallback on_sample_;
  QueryHandler on_query_;
  py::object delete_kind_;
  std::thread worker_;
  std::mutex undeclare_mu_;
  bool undeclared_{false};
};

// A liveliness token or a publisher: one Python object to undeclare.
class Simple : public Entity {
 public:
  explicit Simple(py::object obj) : obj_(std::move(obj)) {}
  ~Simple() override { Undeclare(); }
  void Undeclare() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!obj_) return;
    py::gil_scoped_acquire gil;
    try {
      obj_.attr("undeclare")();
    } catch (py::error_already_set&) {
    }
    obj_ = py::object();
  }
  bool Put(const std::string& payload) {
    std::lock_guard<std::mutex> lock(mu_);
    if (!obj_) return false;
    py::gil_scoped_acquire gil;
    try {
      obj_.attr("put")(py::bytes(payload));
      return true;
    } catch (py::error_already_set&) {
      return false;
    }
  }

 private:
  std::mutex mu_;
  py::object obj_;
};

class DeclarationHandle : public Declaration {
 public:
  explicit DeclarationHandle(std::shared_ptr<Entity> e) : entity_(std::move(e)) {}
  ~DeclarationHandle() override { Undeclare(); }
  void Undeclare() override {
    if (entity_) entity_->Undeclare();
  }

 private:
  std::shared_ptr<Entity> entity_;
};

class PublisherHandle : public Publisher {
 public:
  explicit PublisherHandle(std::shared_ptr<Simple> e) : entity_(std::move(e)) {}
  ~PublisherHandle() override { Undeclare(); }
  bool Put(const std::string& payload) override { return entity_->Put(payload); }
  void Undeclare() override { entity_->Undeclare(); }

 private:
  std::shared_ptr<Simple> entity_;
};

py::object CongestionControl(const py::object& zenoh, Delivery delivery) {
  return zenoh.attr("CongestionControl").attr(delivery == Delivery::kReliable ? "BLOCK" : "DROP");
}

class ZenohBus : public Bus {
 public:
  explicit ZenohBus(const ZenohOptions& options) : state_(std::make_shared<SessionState>()) {
    if (!EmbeddedPython::Running()) throw std::runtime_error("ZenohBus needs a running EmbeddedPython");
    py::gil_scoped_acquire gil;
    try {
      py::object zenoh = py::module_::import("zenoh");
      py::object dumps = py::module_::import("json").attr("dumps");
      py::object config;
      if (!options.config_json.empty()) {
        config = zenoh.attr("Config").attr("from_json5")(options.config_json);
      } else {
        config = zenoh.attr("Config")();
        config.attr("insert_json5")("mode", dumps(options.mode));
        config.attr("insert_json5")("listen/endpoints", dumps(options.listen));
        config.attr("insert_json5")("connect/endpoints", dumps(options.connect));
        config.attr("insert_json5")("scouting/multicast/enabled", dumps(options.multicast_scouting));
        // Same policy as arcloop.bus.reconnect_policy: a restarted peer is found again quickly.
        py::dict retry;
        retry["period_init_ms"] = 50;
        retry["period_max_ms"] = options.retry_max_ms;
        retry["period_increase_factor"] = 1.5;
        config.attr("insert_json5")("connect/retry", dumps(retry));
      }
      state_->zenoh = zenoh;
      state_->session = zenoh.attr("open")(config);
      delete_kind_ = zenoh.attr("SampleKind").attr("DELETE");
    } catch (py::error_already_set& e) {
      std::string what = e.what();
      state_->session = py::object();
      state_->zenoh = py::object();
      delete_kind_ = py::object();
      throw std::runtime_error("cannot open the Zenoh session: " + what);
    }
  }
  ~ZenohBus() override { Close(); }

  std::unique_ptr<Publisher> DeclarePublisher(const std::string& key, Delivery delivery) override {
    ThrowIfClosed();
    py::object pub;
    {
      py::gil_scoped_acquire gil;
      pub = Call([&] {
        return state_->session.attr("declare_publisher")(key, py::arg("congestion_control") =
                                                                  CongestionControl(state_->zenoh, delivery));
      });
    }
    auto entity = std::make_shared<Simple>(std::move(pub));
    state_->Track(entity);
    return std::make_unique<PublisherHandle>(entity);
  }

  bool Put(const std::string& key, const std::string& payload, Delivery delivery) override {
    if (state_->IsClosed()) return false;
    py::gil_scoped_acquire gil;
    try {
      state_->session.attr("put")(key, py::bytes(payload),
                                  py::arg("congestion_control") = CongestionControl(state_->zenoh, delivery));
      return true;
    } catch (py::error_already_set&) {
      return false;
    }
  }

  std::unique_ptr<Declaration> Subscribe(const std::string& key_expr, SampleCallback callback) override {
    return DeclareReceiver(Receiver::Kind::kSamples, std::move(callback), nullptr, [&](const py::object& fifo) {
      return state_->session.attr("declare_subscriber")(key_expr, fifo);
    });
  }

  std::unique_ptr<Declaration> DeclareQueryable(const std::string& key_expr, QueryHandler handler) override {
    return DeclareReceiver(Receiver::Kind::kQueries, nullptr, std::move(handler), [&](const py::object& fifo) {
      return state_->session.attr("declare_queryable")(key_expr, fifo);
    });
  }

  std::unique_ptr<Declaration> SubscribeLiveliness(const std::string& key_expr, SampleCallback callback,
                                                   bool history) override {
    return DeclareReceiver(Receiver::Kind::kSamples, std::move(callback), nullptr, [&](const py::object& fifo) {
      return state_->session.attr("liveliness")().attr("declare_subscriber")(key_expr, fifo,
                                                                             py::arg("history") = history);
    });
  }

  std::vector<Reply> Get(const std::string& selector, const std::string& payload, double timeout_s) override {
    ThrowIfClosed();
    std::vector<Reply> out;
    py::gil_scoped_acquire gil;
    Call([&] {
      py::object replies = payload.empty()
                               ? state_->session.attr("get")(selector, py::arg("timeout") = timeout_s)
                               : state_->session.attr("get")(selector, py::arg("timeout") = timeout_s,
                                                             py::arg("payload") = py::bytes(payload));
      for (py::handle r : replies) {  // iteration blocks in the channel with the GIL released
        Reply reply;
        py::object ok = r.attr("ok");
        if (!ok.is_none()) {
          reply.ok = true;
          reply.key = py::str(ok.attr("key_expr")).cast<std::string>();
          reply.payload = ToBytes(ok.attr("payload"));
        } else {
          reply.payload = ToBytes(r.attr("err").attr("payload"));
        }
        out.push_back(std::move(reply));
      }
      return py::none();
    });
    return out;
  }

  std::unique_ptr<Declaration> DeclareLivelinessToken(const std::string& key) override {
    ThrowIfClosed();
    py::object token;
    {
      py::gil_scoped_acquire gil;
      token = Call([&] { return state_->session.attr("liveliness")().attr("declare_token")(key); });
    }
    auto entity = std::make_shared<Simple>(std::move(token));
    state_->Track(entity);
    return std::make_unique<DeclarationHandle>(entity);
  }

  void Close() override {
    std::vector<std::shared_ptr<Entity>> live;
    {
      std::lock_guard<std::mutex> lock(state_->mu);
      if (state_->closed) return;
      state_->closed = true;
      for (auto& w : state_->entities)
        if (auto e = w.lock()) live.push_back(std::move(e));
      state_->entities.clear();
    }
    for (auto& e : live) e->Undeclare();
    live.clear();
    py::gil_scoped_acquire gil;
    try {
      if (state_->session) state_->session.attr("close")();
    } catch (py::error_already_set&) {
    }
    state_->session = py::object();
    state_->zenoh = py::object();
    delete_kind_ = py::object();
  }

 private:
  void ThrowIfClosed() {
    if (state_->IsClosed()) throw std::runtime_error("the Zenoh bus is closed");
  }

  // Calls into zenoh (GIL held by the caller); turns a Python error into runtime_error.
  template <typename F>
  py::object Call(F&& f) {
    try {
      return f();
    } catch (py::error_already_set& e) {
      throw std::runtime_error(std::string("zenoh: ") + e.what());
    }
  }

  template <typename Declare>
  std::unique_ptr<Declaration> DeclareReceiver(Receiver::Kind kind, SampleCallback on_sample, QueryHandler on_query,
                                               Declare&& declare) {
    ThrowIfClosed();
    std::shared_ptr<Receiver> receiver;
    {
      py::gil_scoped_acquire gil;
      py::object entity = Call([&] {
        // Deep enough that a burst never blocks Zenoh's network thread for long.
        py::object fifo = state_->zenoh.attr("handlers").attr("FifoChannel")(kChannelCapacity);
        return declare(fifo);
      });
      receiver = std::make_shared<Receiver>(kind, std::move(entity), std::move(on_sample), std::move(on_query),
                                            delete_kind_);
    }
    receiver->Start();
    state_->Track(receiver);
    return std::make_unique<DeclarationHandle>(receiver);
  }

  static constexpr int kChannelCapacity = 4096;
  std::shared_ptr<SessionState> state_;
  py::object delete_kind_;
};

}  // namespace

std::unique_ptr<Bus> OpenZenohBus(const ZenohOptions& options) { return std::make_unique<ZenohBus>(options); }

}  // namespace arcloop
