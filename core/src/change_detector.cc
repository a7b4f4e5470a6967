#include "ironcal/change_detector.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "ironcal/residuals.h"

namespace ironcal {

const char* change_event_name(ChangeEvent::Kind k) {
  switch (k) {
    case ChangeEvent::Kind::kReopened: return "reopened";
    case ChangeEvent::Kind::kRolledBack: return "rolled_back";
    case ChangeEvent::Kind::kAccepted: return "accepted";
  }
  return "unknown";
}

void ChangeDetectionConfig::validate() const {
  auto pos = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!pos(short_tau) || !pos(long_tau) || !pos(min_nis) || !pos(ratio) || !pos(hold) || !pos(settle) ||
      !pos(nis_cap) || !pos(quiet_sigma) || short_tau >= long_tau) {
    throw std::invalid_argument(
        "ChangeDetectionConfig: short_tau < long_tau, min_nis, ratio, hold, settle, nis_cap and quiet_sigma "
        "must be > 0");
  }
}

ChangeDetector::ChangeDetector(const ChangeDetectionConfig& config, double sigma_m)
    : config_(config), sigma_m_(sigma_m) {}

namespace {

// The weight of a new sample in an exponentially weighted mean over tau;
// 1 − e^(−u) by its series for the small u of one sample step (this runs
// for every reading).
double ew_weight(double dt, double tau) {
  const double u = dt / tau;
  return u < 0.05 ? u * (1.0 - u * (0.5 - u / 6.0)) : 1.0 - std::exp(-u);
}

}  // namespace

void ChangeDetectorState::StepMoments::add(const Vec3d& Bp, const Vec3d& c_now, double a) {
  b += a * (Bp - b);
  c += a * (c_now - c);
  bb += a * (Bp.squaredNorm() - bb);
  bc += a * (Bp * c_now.transpose() - bc);
  cc += a * (c_now * c_now.transpose() - cc);
}

double ChangeDetectorState::StepMoments::spread(const Mat3d& W0) const {
  // E|Bp − W0·c|² − |E(Bp − W0·c)|², from the moments.
  const double e2 = bb - 2.0 * W0.cwiseProduct(bc).sum() + (W0.transpose() * W0).cwiseProduct(cc).sum();
  return e2 - mean(W0).squaredNorm();
}

void ChangeDetector::record(ChangeEvent::Kind k, double t) {
  state_.last = ChangeEvent{k, t};
  ++state_.counts[static_cast<int>(k)];
}

void ChangeDetector::watch(double t, const Vec3d& Bp, const Vec3d& u, UpdateStatus s, double dt,
                           const Eigen::Quaterniond* q, MagEkf* ekf_ptr) {
  const ChangeDetectionConfig& c = config_;
  MagEkf& ekf_ = *ekf_ptr;
  ChangeDetectorState& d = state_;
  using Snapshot = ChangeDetectorState::Snapshot;
  // Exponentially weighted mean over tau.
  auto ew = [&](double& mean, double x, double tau) { mean += ew_weight(dt, tau) * (x - mean); };
  const EkfState& st = ekf_.state();
  // Started: the NIS is watched from the EKF's second reading on, in the
  // start-up window too (a change there would be solved as a calibration).
  // Settled: a rollback replaces a recursion, not a window.
  const bool started = st.initialized && s != UpdateStatus::kInitialized;
  const bool settled = started && !st.in_init_window;
  if (!q) {  // the rotation from the references to this reading is not known
    for (auto& r : d.refs) r.t = -INFINITY;
    d.have_field = d.have_step = d.refining = false;
  } else if (d.have_field) {
    d.field += ew_weight(dt, ChangeDetectorState::kRefTau) * (*q * u - d.field);
  } else {
    d.field = *q * u;
    d.have_field = true;
  }
  // The step's running means: the reading, and the reference's field
  // carried to it by the gyro's rotation.
  const double quiet = c.quiet_sigma * c.quiet_sigma * sigma_m_ * sigma_m_;
  auto step_add = [&](bool first) {
    d.step.add(Bp, q->conjugate() * d.step_ref.field, first ? 1.0 : ew_weight(dt, c.short_tau));
  };
  // The new prior's V where d is steady; false once the new estimate no
  // longer stands on its prior.
  auto move_prior = [&]() {
    const Mat3d& W0 = ekf_.W0();
    if (d.step.spread(W0) < quiet) ekf_.move_prior_V(d.step.mean(W0));
    return !ekf_.state().initialized || (ekf_.state().in_init_window && !ekf_.determined());
  };
  if (d.refining) {
    // After a re-opening, until the new estimate is determined.
    step_add(false);
    d.refining = t - d.t_reopened < c.settle && move_prior();
  }
  // While a rollback is possible: does the kept calibration explain the
  // readings again?
  if (d.pending) {
    const double e = InverseModel(d.kept.W, d.kept.V)(Bp).norm() - d.kept.F;
    ew(d.kept_ms, e * e, c.short_tau);
    const double sm = sigma_m_;
    d.kept_quiet = d.kept_ms < c.quiet_sigma * c.quiet_sigma * sm * sm ? d.kept_quiet + dt : 0.0;
    if (d.kept_quiet >= c.hold && settled && ekf_.set_calibration(d.kept.W, d.kept.V, d.kept.cov)) {
      d.pending = false;
      d.have_nis = false;
      record(ChangeEvent::Kind::kRolledBack, t);
      return;
    }
    if (t - d.t_reopened >= c.settle) {
      d.pending = false;
      record(ChangeEvent::Kind::kAccepted, t);
    }
  }
  if (!started) {
    d.have_nis = false;
    return;
  }
  if (s != UpdateStatus::kUsed && s != UpdateStatus::kGatedDisturbance && s != UpdateStatus::kSkippedImplausible) {
    return;
  }
  // An implausible reading is as strong evidence as the NIS can count.
  const double nis = s == UpdateStatus::kSkippedImplausible ? c.nis_cap : std::min(c.nis_cap, st.last_nis);
  if (!std::isfinite(nis)) return;
  if (!d.have_nis) {
    d.nis_recent = std::min(nis, c.min_nis);
    d.nis_baseline = 3.0;
    d.alarm_time = 0.0;
    d.have_nis = true;
    return;
  }
  ew(d.nis_recent, nis, c.short_tau);
  const double threshold = std::max(c.min_nis, c.ratio * d.nis_baseline);
  if (d.nis_recent > threshold) {
    // Over the alarm, the attitude-free residual |W⁻¹(Bp − V)| − F (as the
    // rollback watches it) of the two calibrations a re-opening could start
    // from: the newest from before the change, and the config's prior (no
    // iron), both with the field strength from before the change.
    const Snapshot& newest = d.ring[(d.ring_next + 3) % 4];
    if (std::isfinite(newest.t)) {
      const double e_before = InverseModel(newest.W, newest.V)(Bp).norm() - newest.F;
      const double e_bare = ekf_.config_prior()(Bp).norm() - newest.F;
      if (d.alarm_time == 0.0) {
        d.ms_before = e_before * e_before;
        d.ms_bare = e_bare * e_bare;
      } else {
        ew(d.ms_before, e_before * e_before, c.short_tau);
        ew(d.ms_bare, e_bare * e_bare, c.short_tau);
      }
      d.have_ms = true;
    }
    if (d.refining) {
      // An alarm while a re-opening's step is refined (the iron still
      // moving): the step stays measured from the field before the first.
    } else if (q && d.alarm_time == 0.0) {
      // The alarm's first reading: the step is measured from the newest
      // reference from before the change began (the recent NIS mean lags
      // it by about short_tau).
      const ChangeDetectorState::Reference* ref = nullptr;
      for (const auto& r : d.refs) {
        if (r.t <= t - c.short_tau && (!ref || r.t > ref->t)) ref = &r;
      }
      d.have_step = ref != nullptr;
      if (ref) d.step_ref = *ref;
      if (d.have_step) step_add(true);
    } else if (q && d.have_step) {
      step_add(false);
    }
    d.alarm_time += dt;
  } else {
    if (!d.refining) d.have_step = false;
    ChangeDetectorState::Reference& newest_ref = d.refs[(d.refs_next + 3) % 4];
    if (d.have_field && t - newest_ref.t >= 0.5) {
      d.refs[d.refs_next] = ChangeDetectorState::Reference{t, d.field};
      d.refs_next = (d.refs_next + 1) % 4;
    }
    d.have_ms = false;
    d.alarm_time = 0.0;
    ew(d.nis_baseline, nis, c.long_tau);
    const Snapshot& last = d.ring[(d.ring_next + 3) % 4];
    if (t - last.t >= 0.5 && ekf_.determined()) {  // an estimate that stands on the prior is not kept
      const GaugedEstimate g = ekf_.estimate();
      d.ring[d.ring_next] = Snapshot{t, soft_iron_matrix(g.x.data() + kIdxW), g.x.segment<3>(kIdxV),
                                   g.P.bottomRightCorner<9, 9>(), g.x.segment<3>(kIdxBc).norm()};
      d.ring_next = (d.ring_next + 1) % 4;
    }
  }
  if (d.alarm_time < c.hold) return;
  // A change of the iron changes the readings' magnitude; a magnetometer lag
  // or an attitude error under fast rotation only turns them, and the NIS
  // cannot tell the two apart. While the calibration from before the alarm
  // still explains the magnitudes — the rollback's test, RMS within
  // quiet_sigma·σm — the alarm re-opens nothing.
  if (d.have_ms && d.ms_before < quiet) return;
  // Re-open: a fresh EKF with the current estimate as its prior mean. The
  // calibration kept is the newest snapshot from before the alarm began
  // (the recent mean lags the change by about short_tau); a run of alarms
  // keeps the one from before the first.
  const GaugedEstimate g = ekf_.estimate();
  if (!g.x.allFinite() || !(std::abs(soft_iron_matrix(g.x.data() + kIdxW).determinant()) > 1e-6)) return;
  if (!d.pending) {
    const double onset = t - d.alarm_time - c.short_tau;
    const Snapshot* best = nullptr;
    for (const Snapshot& r : d.ring) {
      if (r.t <= onset && (!best || r.t > best->t)) best = &r;
    }
    if (!best) {  // no snapshot old enough: the oldest there is
      for (const Snapshot& r : d.ring) {
        if (std::isfinite(r.t) && (!best || r.t < best->t)) best = &r;
      }
    }
    if (best) {
      d.kept = *best;
      d.kept_ms = 100.0 * quiet;  // not quiet yet
      d.kept_quiet = 0.0;
      for (Snapshot& r : d.ring) r.t = -INFINITY;  // snapshots of the old surroundings are spent
      d.pending = true;
    }
  }
  // The prior is what the EKF outputs until the new surroundings are
  // determined: the config's (no iron by default) where that fits the
  // readings since the change better than the calibration from before it
  // (the iron was taken away). Else the current estimate — but one not yet
  // determined is no better a prior than the one it started from (the
  // change would have been solved into it).
  if (d.have_ms && d.ms_bare < d.ms_before) {
    const EkfConfig& ec = ekf_.config();
    ekf_.reopen(ec.w0, ec.V0);
  } else if (ekf_.determined()) {
    ekf_.reopen(g.x.segment<6>(kIdxW), g.x.segment<3>(kIdxV));
  } else {
    const Vec6d w0 = st.w0;  // copies: reopen() replaces the state they are in
    const Vec3d V0 = st.V0;
    ekf_.reopen(w0, V0);
  }
  // The new prior's V: what makes it reproduce the field from before the
  // change, refined after the re-opening (above).
  d.refining = d.have_step && move_prior();
  d.have_field = false;  // the output's field is averaged afresh under the new prior
  d.t_reopened = t;
  d.have_nis = false;
  d.have_ms = false;
  record(ChangeEvent::Kind::kReopened, t);
}

}  // namespace ironcal
