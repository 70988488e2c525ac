// arcloopd: the real-time daemon. Usage: arcloopd --config config/cell.yaml
// Exit codes: 0 clean stop (SIGINT/SIGTERM), 2 bad command line or config, 1 other failure.
#include <pthread.h>
#include <signal.h>

#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <string>

#include <opencv2/core/utility.hpp>

#include "arcloop/bus/embedded_python.h"
#include "arcloop/util/log.h"
#include "arcloop/util/version.h"
#include "arcloop/bus/zenoh_bus.h"
#include "arcloop/daemon/cell_config.h"
#include "arcloop/daemon/daemon.h"

namespace {

constexpr const char* kUsage =
    "usage: arcloopd --config CELL.yaml [--log-level debug|info|warning|error]\n"
    "       arcloopd --version | --help\n"
    "\n"
    "The arcloop real-time daemon. It joins the cell's Zenoh network (the cell config's\n"
    "zenoh: section), reads the DX200 state (controller.protocol ethernet: the MotoPlus UDP\n"
    "stream on controller.state_host/port; hses: polls RB1, RB2, ST1 and the status over HSES\n"
    "at controller.host:hses_port, controller.state_poll_hz) and the IR camera\n"
    "(camera.source), tracks the flame, turns every frame into a height and\n"
    "publishes each layer's per-segment heights on arcloop/<cell>/layer/<n>/heights.\n"
    "It declares arcloop/<cell>/alive/daemon and answers arcloop/<cell>/daemon/status,\n"
    "arcloop/<cell>/daemon/layer (arm a layer), arcloop/<cell>/layer/<n>/heights and\n"
    "arcloop/<cell>/speed/plan (the speed-profile optimizer); statistics on daemon/stats.\n"
    "Stops cleanly on SIGINT/SIGTERM. Exit 2 on a bad command line or config.\n";

struct Args {
  std::string config;
  std::string log_level = "info";
};

int UsageError(const std::string& msg) {
  std::fprintf(stderr, "arcloopd: error: %s\n%s", msg.c_str(), kUsage);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> const char* {
      if (i + 1 >= argc) return nullptr;
      (void)name;
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "--version") {
      std::printf("arcloopd %s\n", arcloop::Version().c_str());
      return 0;
    } else if (a == "--config") {
      const char* v = value("--config");
      if (v == nullptr) return UsageError("--config needs a file");
      args.config = v;
    } else if (a.rfind("--config=", 0) == 0) {
      args.config = a.substr(9);
    } else if (a == "--log-level") {
      const char* v = value("--log-level");
      if (v == nullptr) return UsageError("--log-level needs a level");
      args.log_level = v;
    } else {
      return UsageError("unknown argument '" + a + "'");
    }
  }
  if (args.config.empty()) return UsageError("--config is required");
  try {
    arcloop::SetLogLevel(arcloop::ParseLogLevel(args.log_level));
  } catch (const std::exception& e) {
    return UsageError(e.what());
  }
  arcloop::SetLogName("arcloopd");
  // OpenCV's functions run on the thread that calls them: a 320x240 frame is too small to share out, and
  // Debian's OpenCV hands each call to TBB workers that then spin and yield for the next one (a tenth of a
  // core of the daemon in a twin build, taken from the other processes on the cell PC; docs/benchmarks.md).
  cv::setNumThreads(0);

  // Block the stop signals in every thread (threads inherit the mask), so that only
  // sigwait below sees them: no handler runs on Zenoh's or Python's threads.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

  int rc = 0;
  try {
    arcloop::EmbeddedPython python;
    {
      arcloop::daemon::CellConfig config;
      try {
        config = arcloop::daemon::LoadCellConfig(args.config);
      } catch (const arcloop::daemon::ConfigError& e) {
        std::fprintf(stderr, "arcloopd: error: %s\n", e.what());
        return 2;
      }
      arcloop::Log(arcloop::LogLevel::kInfo, "arcloopd ", arcloop::Version(), " cell '", config.cell,
                   "' config ", config.source, " (", config.digest.substr(0, 12), ")");
      std::unique_ptr<arcloop::Bus> bus = arcloop::OpenZenohBus(config.zenoh);
      {
        arcloop::daemon::Daemon daemon(*bus, config);
        arcloop::Log(arcloop::LogLevel::kInfo, "ready");
        int sig = 0;
        sigwait(&stop_signals, &sig);
        arcloop::Log(arcloop::LogLevel::kInfo, "stopping on ", strsignal(sig));
        daemon.Stop();
      }
      bus->Close();
    }
    arcloop::Log(arcloop::LogLevel::kInfo, "stopped");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "arcloopd: error: %s\n", e.what());
    rc = 1;
  }
  return rc;
}
