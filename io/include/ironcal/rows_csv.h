// The per-row CSV of a whole-log result (`ironcal calibrate --output`): one
// line per input row —
//   t, cal_m{x,y,z}: the calibrated reading the method gave at that row
//     (online methods: with the estimate at that row, causal; empty where
//     the row has no reading or the estimate had not started),
//   fin_m{x,y,z}: W⁻¹(Bp − V) with the final W, V,
//   status, imu_status: UpdateStatus names, "no_mag"/"no_imu" where absent.
// Numbers in their shortest exact form (they read back bit for bit).
#pragma once

#include <ostream>

#include "ironcal/calibrate.h"

namespace ironcal {

void write_rows_csv(std::ostream& out, const SensorLog& log, const CalibrationResult& r);

}  // namespace ironcal
