// The whole per-sample step (filter + EKF through the Calibrator) on a real
// log, for instruction counts under callgrind: wall time on a shared VM
// drifts by 2x between minutes, the instruction count does not.
//   valgrind --tool=callgrind --toggle-collect='ironcal::measured_pass*'
//       build-bench/ironcal_bench_step [LOG.csv]   (one command line)
// divides by the rows it prints (tools/bench/step_instructions.sh does it).
// The log (default the shared BROAD trial 02, distorted with the paper's
// Table 2) is run once past the start-up window, then once more, shifted in
// time, inside measured_pass: the steady state a navigation stack runs in.
#include <chrono>
#include <cstdio>
#include <string>

#include "ironcal/calibrator.h"
#include "ironcal/log_csv.h"
#include "ironcal/simulator.h"

namespace ironcal {

// Not inlined: callgrind collects inside it alone.
__attribute__((noinline)) long pass(Calibrator& cal, const SensorLog& log, double shift) {
  long used = 0;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) cal.update_imu(log.t[i] + shift, log.gyr[i], log.acc[i]);
    if (log.has_mag[i]) used += cal.update_mag(log.t[i] + shift, log.mag[i]) == UpdateStatus::kUsed;
  }
  return used;
}

__attribute__((noinline)) long measured_pass(Calibrator& cal, const SensorLog& log, double shift) {
  return pass(cal, log, shift);
}

}  // namespace ironcal

int main(int argc, char** argv) {
  using namespace ironcal;
  const std::string path = argc > 1 ? argv[1] : "../shared/data/broad/02_undisturbed_slow_rotation_B.csv";
  SensorLog log = read_log_csv(path);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i]) log.mag[i] = paper_table2_W() * log.mag[i] + paper_table2_V();
  }
  const double span = log.t.back() - log.t.front() + 1.0;
  Calibrator cal;
  pass(cal, log, 0.0);
  const auto t0 = std::chrono::steady_clock::now();
  const long used = measured_pass(cal, log, span);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("rows %zu, readings used %ld, %.0f ns per row\n", log.size(), used, 1e9 * s / log.size());
  return 0;
}
