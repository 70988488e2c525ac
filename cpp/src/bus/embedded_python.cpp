#include "arcloop/bus/embedded_python.h"

#include <pybind11/embed.h>
#include <sys/stat.h>

#include <atomic>
#include <cstdlib>
#include <stdexcept>

namespace py = pybind11;

namespace arcloop {

namespace {
std::atomic<bool> g_running{false};

bool IsExecutableFile(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && (st.st_mode & S_IXUSR);
}
}  // namespace

std::string EmbeddedPython::ResolvePythonExecutable() {
  if (const char* env = std::getenv("ARCLOOP_PYTHON"); env != nullptr && *env != '\0') {
    if (!IsExecutableFile(env)) {
      throw std::runtime_error(std::string("ARCLOOP_PYTHON=") + env + " is not an executable file");
    }
    return env;
  }
  const std::string configured = ARCLOOP_DEFAULT_PYTHON;
  if (!IsExecutableFile(configured)) {
    throw std::runtime_error("the venv python " + configured +
                             " the build was configured with does not exist; run `make setup` or set ARCLOOP_PYTHON");
  }
  return configured;
}

bool EmbeddedPython::Running() { return g_running.load(); }

EmbeddedPython::EmbeddedPython(const std::string& python_executable)
    : python_executable_(python_executable.empty() ? ResolvePythonExecutable() : python_executable) {
  if (g_running.exchange(true)) throw std::runtime_error("an embedded Python interpreter is already running");
  PyConfig config;
  PyConfig_InitPythonConfig(&config);
  // The daemon owns SIGINT/SIGTERM; Python must not install its own handlers.
  config.install_signal_handlers = 0;
  // program_name pointing at the venv's python makes sys.prefix the venv, so its
  // site-packages is on sys.path (PYTHONHOME does not work with a venv).
  PyStatus status = PyConfig_SetBytesString(&config, &config.program_name, python_executable_.c_str());
  if (PyStatus_Exception(status)) {
    PyConfig_Clear(&config);
    g_running = false;
    throw std::runtime_error("cannot set the embedded Python's program name");
  }
  try {
    py::initialize_interpreter(&config, 0, nullptr, /*add_program_dir_to_path=*/false);
  } catch (...) {
    g_running = false;
    throw;
  }
  // Hand the GIL back: every later use takes it with gil_scoped_acquire.
  released_gil_ = PyEval_SaveThread();
}

EmbeddedPython::~EmbeddedPython() {
  PyEval_RestoreThread(static_cast<PyThreadState*>(released_gil_));
  py::finalize_interpreter();
  g_running = false;
}

}  // namespace arcloop
