// Fuzz entry points shared by the libFuzzer binaries (tools/fuzz.sh) and the
// regression test that replays tests/fuzz/corpus/ in the normal suite
// (tests/cpp/fuzz_regression_test.cc). Each returns normally for any input;
// a violated invariant aborts (so libFuzzer reports it as a crash).
#pragma once

#include <cstddef>
#include <cstdint>

namespace ironcal::fuzz {

// Arbitrary bytes as a CSV log: read_log_csv either throws std::invalid_argument or returns a log
// whose rows all have their declared parts; calibrating the result never
// crashes and accounts for every magnetometer row.
void csv_reader(const std::uint8_t* data, std::size_t size);

// Arbitrary bytes as a stream of update calls (IMU or magnetometer, any
// double values including NaN, Inf, huge and denormal, any time order) on
// the public Calibrator: never a crash, and the EKF state and covariance
// stay finite.
void update_api(const std::uint8_t* data, std::size_t size);

}  // namespace ironcal::fuzz
