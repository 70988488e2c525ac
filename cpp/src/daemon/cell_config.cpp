#include "arcloop/daemon/cell_config.h"

#include <pybind11/embed.h>

namespace py = pybind11;

namespace arcloop::daemon {

CellConfig LoadCellConfig(const std::string& path) {
  std::string text;
  {
    py::gil_scoped_acquire gil;
    py::object module;
    py::object config_error;
    // Both names are looked up before the call, so the error path never raises inside a handler.
    try {
      module = py::module_::import("arcloop.config.cell");
      config_error = module.attr("ConfigError");
    } catch (py::error_already_set& e) {
      throw std::runtime_error(std::string("cannot import arcloop.config.cell in the embedded Python: ") + e.what());
    }
    try {
      text = module.attr("cell_config_json")(path).cast<std::string>();
    } catch (py::error_already_set& e) {
      if (e.matches(config_error)) throw ConfigError(py::str(e.value()).cast<std::string>());
      throw std::runtime_error(std::string(path) + ": " + e.what());
    }
  }
  CellConfig cfg;
  cfg.raw = nlohmann::json::parse(text);
  cfg.cell = cfg.raw.at("cell").get<std::string>();
  const auto& z = cfg.raw.at("zenoh");
  cfg.zenoh.mode = z.at("mode").get<std::string>();
  cfg.zenoh.listen = z.at("listen").get<std::vector<std::string>>();
  cfg.zenoh.connect = z.at("connect").get<std::vector<std::string>>();
  cfg.zenoh.multicast_scouting = z.at("multicast_scouting").get<bool>();
  cfg.zenoh.retry_max_ms = z.at("retry_max_ms").get<int>();
  cfg.zenoh.config_json = cfg.raw.at("_zenoh_config").dump();
  cfg.digest = cfg.raw.at("_digest").get<std::string>();
  cfg.source = cfg.raw.at("_source").get<std::string>();
  return cfg;
}

}  // namespace arcloop::daemon
