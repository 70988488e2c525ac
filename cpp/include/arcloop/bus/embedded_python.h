#pragma once
// The process's one embedded CPython interpreter (pybind11 embed), started from the
// project's venv so its site-packages (eclipse-zenoh, arcloop) import without PYTHONPATH.
// Construct once in main() before any bus; destroy after every bus is closed (the Zenoh
// objects must be gone before finalisation, or the process hangs at exit).
#include <string>

namespace arcloop {

class EmbeddedPython {
 public:
  EmbeddedPython(const EmbeddedPython&) = delete;
  EmbeddedPython& operator=(const EmbeddedPython&) = delete;

  /// Starts the interpreter with `program_name` = `python_executable` (empty: see
  /// ResolvePythonExecutable) and no signal handlers of its own, then releases the GIL
  /// so that any thread can take it. Throws std::runtime_error when it cannot start.
  explicit EmbeddedPython(const std::string& python_executable = "");
  /// Re-takes the GIL and finalises the interpreter.
  ~EmbeddedPython();

  /// The interpreter to start from: $ARCLOOP_PYTHON if set, else the venv python the
  /// project was configured with (CMake's Python_EXECUTABLE). Throws if it does not exist.
  static std::string ResolvePythonExecutable();
  /// True while an EmbeddedPython exists in this process.
  static bool Running();
  const std::string& python_executable() const { return python_executable_; }

 private:
  std::string python_executable_;
  void* released_gil_{nullptr};  // PyThreadState* saved by PyEval_SaveThread
};

}  // namespace arcloop
