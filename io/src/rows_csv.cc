#include "ironcal/rows_csv.h"

#include <string>

#include "ironcal/residuals.h"
#include "ironcal/result_fields.h"

namespace ironcal {

void write_rows_csv(std::ostream& out, const SensorLog& log, const CalibrationResult& r) {
  out << "t,cal_mx,cal_my,cal_mz,fin_mx,fin_my,fin_mz,status,imu_status\n";
  const InverseModel final_model(r.W, r.V);
  std::string line;
  for (std::size_t i = 0; i < log.size(); ++i) {
    line = format_number(log.t[i]);
    for (int k = 0; k < 3; ++k) {
      line += ',';
      if (r.has_cal[i] && std::isfinite(r.cal[i][k])) line += format_number(r.cal[i][k]);
    }
    const bool fin = log.has_mag[i] && log.mag[i].allFinite();
    const Vec3d b = fin ? final_model(log.mag[i]) : Vec3d::Zero();
    for (int k = 0; k < 3; ++k) {
      line += ',';
      if (fin && std::isfinite(b[k])) line += format_number(b[k]);
    }
    line += ',';
    line += log.has_mag[i] ? status_name(r.mag_status[i]) : "no_mag";
    line += ',';
    line += log.has_imu[i] ? status_name(r.imu_status[i]) : "no_imu";
    line += '\n';
    out << line;
  }
}

}  // namespace ironcal
