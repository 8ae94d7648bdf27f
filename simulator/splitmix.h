// splitmix64 (Steele, Lea and Flood's SplittableRandom finalizer): specified to the bit, unlike the
// standard distributions, so what it draws is the same on every platform. One copy for the generated
// worlds, the engine's seed mixing and the trainer's dropout masks.
#ifndef NAVCHAT_SIMULATOR_SPLITMIX_H_
#define NAVCHAT_SIMULATOR_SPLITMIX_H_

#include <cstdint>

namespace navchat::sim {

// The finalizer: z + golden ratio, mixed.
inline uint64_t SplitMix(uint64_t z) {
  z += 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// The generator: the finalizer over a counter stepping by the golden ratio.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    const uint64_t z = SplitMix(state_);
    state_ += 0x9E3779B97F4A7C15ULL;
    return z;
  }

 private:
  uint64_t state_;
};

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_SPLITMIX_H_
