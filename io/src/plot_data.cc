#include "ironcal/plot_data.h"

#include <cmath>
#include <fstream>
#include <iomanip>
#include <stdexcept>

#include "ironcal/json.h"
#include "ironcal/residuals.h"

namespace ironcal {

void write_plot_data(const std::string& dir, const std::string& log_name, const SensorLog& log,
                     const CalibrationResult& r) {
  {
    std::ofstream json(dir + "/result.json");
    if (!json) throw std::invalid_argument(dir + ": cannot write (does the directory exist?)");
    write_result_json(json, r, log_name);
  }
  std::ofstream out(dir + "/rows.csv");
  if (!out) throw std::invalid_argument(dir + "/rows.csv: cannot write");
  out << "t,mx,my,mz,cal_mx,cal_my,cal_mz,fin_mx,fin_my,fin_mz,gyro_norm,status";
  const char* const kW[6] = {"W11", "W22", "W33", "W12", "W13", "W23"};
  const char* const kV[3] = {"V_x", "V_y", "V_z"};
  if (r.history) {
    for (const char* w : kW) out << ',' << w << ",sigma_" << w;
    for (const char* v : kV) out << ',' << v << ",sigma_" << v;
  }
  out << '\n' << std::setprecision(9);
  const InverseModel final_model(r.W, r.V);
  double gyro_norm = NAN;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) gyro_norm = log.gyr[i].norm();
    if (!log.has_mag[i] || !log.mag[i].allFinite()) continue;
    const Vec3d fin = final_model(log.mag[i]);
    out << log.t[i] << ',' << log.mag[i][0] << ',' << log.mag[i][1] << ',' << log.mag[i][2];
    for (int k = 0; k < 3; ++k) out << ',' << (r.has_cal[i] ? r.cal[i][k] : NAN);
    out << ',' << fin[0] << ',' << fin[1] << ',' << fin[2] << ',' << gyro_norm << ',' << status_name(r.mag_status[i]);
    if (r.history) {
      const auto& h = *r.history;
      for (int k = 0; k < 6; ++k) out << ',' << h.w[i][k] << ',' << h.sigma_w[i][k];
      for (int k = 0; k < 3; ++k) out << ',' << h.V[i][k] << ',' << h.sigma_V[i][k];
    }
    out << '\n';
  }
}

}  // namespace ironcal
