// libFuzzer entry: built by tools/fuzz.sh with -DIRONCAL_FUZZ_TARGET=csv_reader
// or update_api.
#include <cstddef>
#include <cstdint>

#include "fuzz_targets.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  ironcal::fuzz::IRONCAL_FUZZ_TARGET(data, size);
  return 0;
}
