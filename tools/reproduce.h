// `ironcal reproduce`: the three experiments of Li et al. 2020 on simulated
// data modelled on the paper's set-up (100 Hz, σm² = 0.7 µT², Table 2's
// "mag-raw" W and V, 52.6 µT), and on the real logs in tests/data where they
// fit; each table is printed beside the paper's own figures.
#pragma once

#include <ostream>
#include <string>

namespace ironcal {

struct ReproduceOptions {
  std::string experiment = "all";  // convenience | accuracy | stability | all
  bool short_mode = false;         // shorter motions and rest, for the test suite
  std::string data_dir;            // trimmed real logs (tests/data); empty: skip them
  unsigned seed = 1;
};

// Runs the experiments (deterministic for a seed) and prints the tables.
// Throws std::invalid_argument for an unknown experiment.
void reproduce(const ReproduceOptions& options, std::ostream& out);

}  // namespace ironcal
