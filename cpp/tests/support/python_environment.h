#pragma once
// Test support: one embedded interpreter for the whole test binary (a Zenoh/pyo3 module
// cannot be initialised twice in one process).
#include <gtest/gtest.h>

#include <memory>

#include "arcloop/bus/embedded_python.h"

namespace arcloop::testing {

class PythonEnvironment : public ::testing::Environment {
 public:
  void SetUp() override { python_ = std::make_unique<EmbeddedPython>(); }
  void TearDown() override { python_.reset(); }

 private:
  std::unique_ptr<EmbeddedPython> python_;
};

}  // namespace arcloop::testing
