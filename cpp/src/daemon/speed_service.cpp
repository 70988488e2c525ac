#include "arcloop/daemon/speed_service.h"

#include "arcloop/daemon/message_limits.h"

#include <cmath>
#include <string>

#include "arcloop/util/throw.h"

namespace arcloop::daemon {
namespace {

Eigen::VectorXd Vector(const nlohmann::json& j, const char* name) {
  ARCLOOP_THROW_UNLESS(j.is_array(), "speed request: '", name, "' must be an array of numbers");
  Eigen::VectorXd v(static_cast<Eigen::Index>(j.size()));
  for (size_t i = 0; i < j.size(); ++i) {
    ARCLOOP_THROW_UNLESS(j[i].is_number(), "speed request: '", name, "'[", i, "] must be a number");
    v[static_cast<Eigen::Index>(i)] = j[i].get<double>();
  }
  return v;
}

// A scalar or an array of n values.
Eigen::VectorXd Bound(const nlohmann::json& request, const char* name, int n) {
  ARCLOOP_THROW_UNLESS(request.contains(name), "speed request: '", name, "' is required");
  const auto& j = request.at(name);
  if (j.is_number()) return Eigen::VectorXd::Constant(n, j.get<double>());
  Eigen::VectorXd v = Vector(j, name);
  ARCLOOP_THROW_UNLESS(v.size() == n, "speed request: '", name, "' has ", v.size(), " values, expected ", n);
  return v;
}

double Number(const nlohmann::json& request, const char* name, double fallback, bool required) {
  if (!request.contains(name) || request.at(name).is_null()) {
    ARCLOOP_THROW_UNLESS(!required, "speed request: '", name, "' is required");
    return fallback;
  }
  ARCLOOP_THROW_UNLESS(request.at(name).is_number(), "speed request: '", name, "' must be a number");
  return request.at(name).get<double>();
}

nlohmann::json Indices(const SpeedSolution& s, int which) {
  nlohmann::json out = nlohmann::json::array();
  for (Eigen::Index k = 0; k < s.active.size(); ++k)
    if (s.active[k] == which) out.push_back(k);
  return out;
}

}  // namespace

nlohmann::json SpeedService::Solve(const nlohmann::json& request) {
  ARCLOOP_THROW_UNLESS(request.is_object(), "speed request: expected a JSON object");
  ARCLOOP_THROW_UNLESS(request.contains("dh_target"), "speed request: 'dh_target' is required");
  // The count before any vector is built: a huge request is refused before it allocates.
  if (request.at("dh_target").is_array()) CheckSegmentCount(request.at("dh_target").size(), "speed request: 'dh_target'");
  const Eigen::VectorXd dh = Vector(request.at("dh_target"), "dh_target");
  const int n = static_cast<int>(dh.size());
  ARCLOOP_THROW_UNLESS(n >= 1, "speed request: 'dh_target' is empty");
  SpeedProblem problem(n);
  problem.dh_target = dh;
  problem.a = Number(request, "a", 0, true);
  problem.b = Number(request, "b", 0, true);
  problem.beta = Number(request, "beta", 0.0, false);
  problem.alpha = Number(request, "alpha", 0.0, false);
  problem.v_min = Bound(request, "v_min", n);
  problem.v_max = Bound(request, "v_max", n);
  if (request.contains("weights") && !request.at("weights").is_null()) problem.weights = Bound(request, "weights", n);
  if (request.contains("v_prev") && !request.at("v_prev").is_null()) problem.v_prev = Bound(request, "v_prev", n);
  const SpeedProblemCheck check = CheckSpeedProblem(problem);
  ARCLOOP_THROW_UNLESS(check.ok(), "speed request: '", check.argument ? check.argument : "?", "' ",
                       check.message ? check.message : "", check.index >= 0 ? " at index " : "",
                       check.index >= 0 ? std::to_string(check.index) : std::string());
  Eigen::VectorXd v0(n);
  const bool has_v0 = request.contains("v0") && !request.at("v0").is_null();
  if (has_v0) {
    v0 = Bound(request, "v0", n);
    const SpeedProblemCheck c0 = CheckInitialSpeeds(problem, v0);
    ARCLOOP_THROW_UNLESS(c0.ok(), "speed request: 'v0' ", c0.message ? c0.message : "");
  }

  SpeedSolution solution(n);
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto& opt = optimizers_[n];
    if (!opt) opt = std::make_unique<SpeedOptimizer>(n);
    if (has_v0) opt->Solve(problem, v0, &solution);
    else opt->Solve(problem, &solution);
    ++solved_;
  }
  nlohmann::json v = nlohmann::json::array();
  for (Eigen::Index k = 0; k < n; ++k) v.push_back(solution.v[k]);
  const auto& info = solution.info;
  return {{"v", v},
          {"status", ToString(info.status)},
          {"converged", solution.converged()},
          {"objective", info.objective},
          {"kkt_residual", info.kkt_residual},
          {"iterations", info.iterations},
          {"qp_iterations", info.qp_iterations},
          {"active_lower", Indices(solution, -1)},
          {"active_upper", Indices(solution, +1)},
          {"solve_time_s", info.solve_time}};
}

long SpeedService::solved() const {
  std::lock_guard<std::mutex> lock(mu_);
  return solved_;
}

}  // namespace arcloop::daemon
