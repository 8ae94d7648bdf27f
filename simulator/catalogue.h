// The built-in world's vocabulary: room types with their sizes and floors, and household object
// categories (the 81 CVDN targets among them) with how likely each room type holds them.
#ifndef NAVCHAT_SIMULATOR_CATALOGUE_H_
#define NAVCHAT_SIMULATOR_CATALOGUE_H_

#include <span>
#include <string>
#include <vector>

#include "absl/strings/string_view.h"

namespace navchat::sim {

// Room types, in feature order (docs/world.md).
enum class RoomType : int {
  kBedroom, kBathroom, kKitchen, kLivingRoom, kDiningRoom, kHallway, kOffice, kLaundry, kCloset, kGarage,
  kStairwell, kEntryway,
};
inline constexpr int kNumRoomTypes = 12;

absl::string_view RoomTypeName(RoomType type);  // "living room"
// -1 when `name` is not a room type name.
int RoomTypeIndex(absl::string_view name);

struct ObjectKind {
  const char* name;        // as CVDN spells it: "chestofdrawer"
  const char* words;       // as a person says it: "chest of drawers"
  float affinity[kNumRoomTypes];  // probability that a room of each type holds one
};

// Every object category, in feature order. The first 81 are the CVDN target categories.
std::span<const ObjectKind> Objects();
inline constexpr int kNumCvdnTargets = 81;
// -1 when unknown.
int ObjectIndex(absl::string_view name);

// The room type a set of objects suggests (argmax of summed log-affinities), for real houses whose
// annotations name objects but not room types; -1 when `objects` is empty.
int InferRoomType(std::span<const int> objects);

}  // namespace navchat::sim

#endif  // NAVCHAT_SIMULATOR_CATALOGUE_H_
