// A calibration in the forms other tools take. Each form states its
// convention; all apply in the frame of the logged magnetometer (after
// ironcal's unit conversion of the log) and reproduce Bc = W⁻¹(Bp − V).
//
//   fusion     x-io Fusion FusionCalibrationMagnetic:
//              calibrated = softIronMatrix · (uncalibrated − hardIronOffset);
//              softIronMatrix = W⁻¹ (row-major FusionMatrix), hardIronOffset = V, µT.
//   matlab     MATLAB magcal's A, b:  C = (D − b)·A  with readings as rows;
//              A = W⁻ᵀ (= W⁻¹, W is symmetric), b = V (1×3), µT; expmfs = F.
//   ardupilot  COMPASS_OFS_*, COMPASS_DIA_*, COMPASS_ODI_* (AP_Compass_Backend::
//              correct_field): field += OFS; field = M·field with
//              M = [DIA_X ODI_X ODI_Y; ODI_X DIA_Y ODI_Z; ODI_Y ODI_Z DIA_Z].
//              OFS = −V in milligauss (1 µT = 10 mG), M = W⁻¹. ArduPilot applies
//              them after its orientation rotation (COMPASS_ORIENT, AHRS_ORIENTATION):
//              the log must be in that rotated (vehicle) frame.
//   px4        CAL_MAG0_{X,Y,Z}OFF, CAL_MAG0_{X,Y,Z}SCALE, CAL_MAG0_{X,Y,Z}ODIAG
//              (PX4 calibration::Magnetometer::Correct): corrected =
//              R·(S·(data − OFF)), S = [XSCALE XODIAG YODIAG; XODIAG YSCALE ZODIAG;
//              YODIAG ZODIAG ZSCALE]. OFF = V in gauss (1 µT = 0.01 G), S = W⁻¹;
//              PX4 rotates afterwards, so these are in the sensor frame as logged.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "ironcal/conventions.h"

namespace ironcal {

enum class ExportFormat { kFusion, kMatlab, kArduPilot, kPx4 };
const char* export_format_name(ExportFormat f);  // "fusion", "matlab", "ardupilot", "px4"
ExportFormat export_format_from_name(const std::string& name);  // throws std::invalid_argument
std::vector<ExportFormat> all_export_formats();

// Writes the calibration in the format's own file form: a C snippet
// (fusion), a MATLAB script (matlab), a Mission Planner .parm file
// (ardupilot) or a QGroundControl parameter file (px4). Every file starts
// with comments stating the convention and the field strength.
// W, V as estimated (µT), field_strength the calibrated |Bc| (µT).
void write_export(std::ostream& out, const Mat3d& W, const Vec3d& V, double field_strength, ExportFormat f);

// Named parameter values of the format, in its units (for the JSON report):
// e.g. {"COMPASS_OFS_X", -123.4}, or {"A11", ...} for MATLAB.
std::vector<std::pair<std::string, double>> export_parameters(const Mat3d& W, const Vec3d& V, double field_strength,
                                                              ExportFormat f);

}  // namespace ironcal
