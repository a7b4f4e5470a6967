#include "ironcal/status.h"

namespace ironcal {

const char* status_name(UpdateStatus s) {
  switch (s) {
    case UpdateStatus::kUsed: return "used";
    case UpdateStatus::kUsedGyroOnly: return "used_gyro_only";
    case UpdateStatus::kInitialized: return "initialized";
    case UpdateStatus::kSkippedNonFinite: return "skipped_non_finite";
    case UpdateStatus::kSkippedTimeNotIncreasing: return "skipped_time_not_increasing";
    case UpdateStatus::kSkippedRepeated: return "skipped_repeated";
    case UpdateStatus::kSkippedNotInitialized: return "skipped_not_initialized";
    case UpdateStatus::kGapReinitialized: return "gap_reinitialized";
    case UpdateStatus::kGatedDisturbance: return "gated_disturbance";
    case UpdateStatus::kSaturated: return "saturated";
    case UpdateStatus::kSkippedStuck: return "skipped_stuck";
    case UpdateStatus::kSkippedImplausible: return "skipped_implausible_field";
    case UpdateStatus::kNumericalFailure: return "numerical_failure";
    case UpdateStatus::kAbsent: return "absent";
  }
  return "unknown";
}

std::uint64_t StatusCounts::total() const {
  std::uint64_t t = 0;
  for (auto v : n) t += v;
  return t - (*this)[UpdateStatus::kAbsent];
}

std::uint64_t StatusCounts::used() const {
  return (*this)[UpdateStatus::kUsed] + (*this)[UpdateStatus::kUsedGyroOnly] +
         (*this)[UpdateStatus::kInitialized] + (*this)[UpdateStatus::kGapReinitialized] +
         (*this)[UpdateStatus::kSaturated];
}

}  // namespace ironcal
