#include "ironcal/export.h"

#include <iomanip>
#include <stdexcept>

#include <Eigen/LU>

namespace ironcal {
namespace {

constexpr double kMilligaussPerMicrotesla = 10.0;
constexpr double kGaussPerMicrotesla = 0.01;

struct Inverse {
  Mat3d S;  // W⁻¹
  Vec3d h;  // V, µT
};
Inverse inverse_form(const Mat3d& W, const Vec3d& V) { return {W.inverse(), V}; }

const char* const kXyz[3] = {"X", "Y", "Z"};

}  // namespace

const char* export_format_name(ExportFormat f) {
  switch (f) {
    case ExportFormat::kFusion: return "fusion";
    case ExportFormat::kMatlab: return "matlab";
    case ExportFormat::kArduPilot: return "ardupilot";
    case ExportFormat::kPx4: return "px4";
  }
  return "unknown";
}

std::vector<ExportFormat> all_export_formats() {
  return {ExportFormat::kFusion, ExportFormat::kMatlab, ExportFormat::kArduPilot, ExportFormat::kPx4};
}

ExportFormat export_format_from_name(const std::string& name) {
  for (ExportFormat f : all_export_formats()) {
    if (name == export_format_name(f)) return f;
  }
  throw std::invalid_argument("unknown export format '" + name + "' (expected fusion, matlab, ardupilot or px4)");
}

std::vector<std::pair<std::string, double>> export_parameters(const Mat3d& W, const Vec3d& V, double field_strength,
                                                              ExportFormat f) {
  const Inverse x = inverse_form(W, V);
  std::vector<std::pair<std::string, double>> p;
  switch (f) {
    case ExportFormat::kFusion:
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) p.emplace_back("softIronMatrix" + std::to_string(i + 1) + std::to_string(j + 1), x.S(i, j));
      for (int i = 0; i < 3; ++i) p.emplace_back(std::string("hardIronOffset") + kXyz[i], x.h[i]);
      break;
    case ExportFormat::kMatlab: {
      const Mat3d A = x.S.transpose();
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) p.emplace_back("A" + std::to_string(i + 1) + std::to_string(j + 1), A(i, j));
      for (int i = 0; i < 3; ++i) p.emplace_back("b" + std::to_string(i + 1), x.h[i]);
      p.emplace_back("expmfs", field_strength);
      break;
    }
    case ExportFormat::kArduPilot:
      for (int i = 0; i < 3; ++i) p.emplace_back(std::string("COMPASS_OFS_") + kXyz[i], -kMilligaussPerMicrotesla * x.h[i]);
      for (int i = 0; i < 3; ++i) p.emplace_back(std::string("COMPASS_DIA_") + kXyz[i], x.S(i, i));
      p.emplace_back("COMPASS_ODI_X", x.S(0, 1));
      p.emplace_back("COMPASS_ODI_Y", x.S(0, 2));
      p.emplace_back("COMPASS_ODI_Z", x.S(1, 2));
      break;
    case ExportFormat::kPx4:
      for (int i = 0; i < 3; ++i) p.emplace_back(std::string("CAL_MAG0_") + kXyz[i] + "OFF", kGaussPerMicrotesla * x.h[i]);
      for (int i = 0; i < 3; ++i) p.emplace_back(std::string("CAL_MAG0_") + kXyz[i] + "SCALE", x.S(i, i));
      p.emplace_back("CAL_MAG0_XODIAG", x.S(0, 1));
      p.emplace_back("CAL_MAG0_YODIAG", x.S(0, 2));
      p.emplace_back("CAL_MAG0_ZODIAG", x.S(1, 2));
      break;
  }
  return p;
}

void write_export(std::ostream& out, const Mat3d& W, const Vec3d& V, double field_strength, ExportFormat f) {
  const Inverse x = inverse_form(W, V);
  out << std::setprecision(10);
  const auto params = export_parameters(W, V, field_strength, f);
  switch (f) {
    case ExportFormat::kFusion:
      out << "// ironcal calibration for x-io Fusion (FusionCalibrationMagnetic):\n"
             "//   calibrated = softIronMatrix * (uncalibrated - hardIronOffset)\n"
             "// uT, frame of the logged magnetometer; calibrated field strength "
          << field_strength << " uT\n";
      out << "const FusionMatrix softIronMatrix = {";
      for (int k = 0; k < 9; ++k) out << (k ? ", " : "") << x.S(k / 3, k % 3);
      out << "};\nconst FusionVector hardIronOffset = {" << x.h[0] << ", " << x.h[1] << ", " << x.h[2] << "};\n";
      break;
    case ExportFormat::kMatlab:
      out << "% ironcal calibration in MATLAB magcal's form: C = (D - b) * A, readings D as rows (uT)\n"
             "% frame of the logged magnetometer; expmfs: calibrated field strength (uT)\n";
      out << "A = [";
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) out << (j ? " " : "") << x.S(j, i);
        out << (i < 2 ? "; " : "");
      }
      out << "];\nb = [" << x.h[0] << " " << x.h[1] << " " << x.h[2] << "];\nexpmfs = " << field_strength << ";\n";
      break;
    case ExportFormat::kArduPilot:
      out << "# ironcal calibration as ArduPilot compass parameters (Mission Planner .parm)\n"
             "# field += COMPASS_OFS (milligauss); field = [DIA_X ODI_X ODI_Y; ODI_X DIA_Y ODI_Z; ODI_Y ODI_Z DIA_Z] * field\n"
             "# applied after ArduPilot's orientation rotation: the log must be in that (vehicle) frame\n";
      for (const auto& [name, v] : params) out << name << "," << v << "\n";
      break;
    case ExportFormat::kPx4:
      out << "# ironcal calibration as PX4 parameters (QGroundControl parameter file)\n"
             "# corrected = R_rot * (S * (data - OFF)), OFF in gauss, S = [XSCALE XODIAG YODIAG; XODIAG YSCALE ZODIAG; "
             "YODIAG ZODIAG ZSCALE]\n"
             "# sensor frame as logged (PX4 applies CAL_MAG0_ROT afterwards)\n"
             "# Vehicle-Id\tComponent-Id\tName\tValue\tType\n";
      for (const auto& [name, v] : params) out << "1\t1\t" << name << "\t" << v << "\t9\n";
      break;
  }
}

}  // namespace ironcal
