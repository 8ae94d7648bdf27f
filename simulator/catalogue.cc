#include "simulator/catalogue.h"

#include <cmath>

#include "absl/container/flat_hash_map.h"

namespace navchat::sim {
namespace {

constexpr const char* kRoomNames[kNumRoomTypes] = {"bedroom", "bathroom", "kitchen", "living room",
                                                   "dining room", "hallway", "office", "laundry room",
                                                   "closet", "garage", "stairwell", "entryway"};

// Affinities by room type:        bed  bath kitch livin dinin hall offic laund clos garag stair entry
constexpr ObjectKind kObjects[] = {
    {"airconditioner", "air conditioner", {.3f, 0, .05f, .3f, .1f, 0, .3f, 0, 0, .1f, 0, 0}},
    {"basin", "basin", {0, .6f, .2f, 0, 0, 0, 0, .3f, 0, .1f, 0, 0}},
    {"basket", "basket", {.2f, .3f, .2f, .1f, 0, 0, .05f, .6f, .3f, .1f, 0, .1f}},
    {"bed", "bed", {.97f, 0, 0, 0, 0, 0, .05f, 0, 0, 0, 0, 0}},
    {"book", "book", {.3f, 0, .05f, .3f, .05f, .05f, .6f, 0, .1f, 0, 0, 0}},
    {"bookcase", "bookcase", {.2f, 0, 0, .35f, .05f, .1f, .7f, 0, 0, 0, 0, .05f}},
    {"bottle", "bottle", {.05f, .3f, .5f, .05f, .2f, 0, 0, .2f, 0, .1f, 0, 0}},
    {"bowl", "bowl", {0, 0, .6f, .1f, .5f, 0, 0, 0, 0, 0, 0, 0}},
    {"box", "box", {.2f, 0, .05f, .05f, 0, .05f, .2f, .2f, .5f, .6f, .05f, .05f}},
    {"bucket", "bucket", {0, .15f, .1f, 0, 0, 0, 0, .5f, .1f, .4f, 0, 0}},
    {"candle", "candle", {.15f, .3f, .05f, .3f, .4f, 0, 0, 0, 0, 0, 0, .1f}},
    {"chandelier", "chandelier", {.1f, 0, .05f, .3f, .6f, .15f, 0, 0, 0, 0, .2f, .35f}},
    {"chest", "chest", {.3f, 0, 0, .15f, 0, .1f, 0, 0, .2f, .1f, 0, .1f}},
    {"chestofdrawer", "chest of drawers", {.6f, 0, 0, .05f, 0, .1f, .05f, 0, .2f, 0, 0, .05f}},
    {"chimney", "chimney", {0, 0, .1f, .25f, .05f, 0, 0, 0, 0, 0, 0, 0}},
    {"clock", "clock", {.2f, 0, .3f, .3f, .3f, .1f, .2f, 0, 0, 0, 0, .2f}},
    {"clothesdryer", "clothes dryer", {0, .05f, 0, 0, 0, 0, 0, .9f, .05f, .2f, 0, 0}},
    {"coatrack", "coat rack", {.05f, 0, 0, 0, 0, .3f, 0, .05f, .3f, .05f, 0, .6f}},
    {"computer", "computer", {.15f, 0, 0, .1f, 0, 0, .85f, 0, 0, 0, 0, 0}},
    {"cushion", "cushion", {.3f, 0, 0, .7f, .1f, 0, .05f, 0, 0, 0, 0, .05f}},
    {"desk", "desk", {.3f, 0, 0, .1f, 0, 0, .95f, 0, 0, .05f, 0, 0}},
    {"dishwasher", "dishwasher", {0, 0, .7f, 0, 0, 0, 0, .05f, 0, 0, 0, 0}},
    {"displaycase", "display case", {0, 0, .05f, .2f, .3f, .1f, .1f, 0, 0, 0, 0, .1f}},
    {"doll", "doll", {.3f, 0, 0, .1f, 0, 0, 0, 0, .1f, 0, 0, 0}},
    {"dresser", "dresser", {.6f, .1f, 0, 0, 0, .05f, 0, 0, .2f, 0, 0, 0}},
    {"easel", "easel", {.05f, 0, 0, .1f, 0, 0, .15f, 0, 0, .1f, 0, 0}},
    {"faucet", "faucet", {0, .8f, .7f, 0, 0, 0, 0, .4f, 0, .1f, 0, 0}},
    {"firealarm", "fire alarm", {.2f, 0, .3f, .1f, 0, .5f, 0, .1f, 0, .1f, .3f, .2f}},
    {"fireextinguisher", "fire extinguisher", {0, 0, .3f, 0, 0, .15f, 0, .1f, 0, .3f, .05f, .05f}},
    {"fireplace", "fireplace", {.1f, 0, 0, .6f, .15f, 0, .05f, 0, 0, 0, 0, 0}},
    {"floorlamp", "floor lamp", {.3f, 0, 0, .5f, .05f, .05f, .3f, 0, 0, 0, 0, .1f}},
    {"fridge", "fridge", {0, 0, .95f, 0, 0, 0, 0, .05f, 0, .2f, 0, 0}},
    {"guitar", "guitar", {.15f, 0, 0, .15f, 0, 0, .1f, 0, .05f, .05f, 0, 0}},
    {"hanger", "hanger", {.2f, 0, 0, 0, 0, .05f, 0, .3f, .8f, 0, 0, .2f}},
    {"heater", "heater", {.2f, .2f, 0, .15f, 0, .1f, .1f, .1f, 0, .2f, 0, .05f}},
    {"ladder", "ladder", {0, 0, 0, 0, 0, 0, 0, .15f, .1f, .5f, 0, 0}},
    {"lamp", "lamp", {.8f, .1f, .1f, .6f, .2f, .2f, .6f, 0, 0, 0, .1f, .3f}},
    {"mat", "mat", {.05f, .6f, .3f, 0, 0, .1f, 0, .2f, 0, .1f, 0, .6f}},
    {"microwave", "microwave", {0, 0, .85f, 0, 0, 0, 0, 0, 0, .05f, 0, 0}},
    {"nightstand", "nightstand", {.85f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}},
    {"ottoman", "ottoman", {.2f, 0, 0, .45f, 0, 0, .05f, 0, 0, 0, 0, .05f}},
    {"painting", "painting", {.3f, .05f, .1f, .5f, .5f, .35f, .2f, 0, 0, 0, .3f, .4f}},
    {"papertowel", "paper towel", {0, .3f, .6f, 0, 0, 0, 0, .2f, 0, .1f, 0, 0}},
    {"phone", "phone", {.1f, 0, .1f, .1f, 0, 0, .3f, 0, 0, 0, 0, .05f}},
    {"photo", "photo", {.3f, .05f, .1f, .4f, .2f, .3f, .3f, 0, 0, 0, .15f, .3f}},
    {"piano", "piano", {0, 0, 0, .2f, .05f, 0, .05f, 0, 0, 0, 0, .05f}},
    {"picture", "picture", {.4f, .2f, .2f, .5f, .4f, .5f, .3f, 0, 0, 0, .3f, .4f}},
    {"pillow", "pillow", {.9f, 0, 0, .5f, 0, 0, .05f, 0, .1f, 0, 0, 0}},
    {"pipe", "pipe", {0, .2f, .1f, 0, 0, 0, 0, .4f, 0, .4f, 0, 0}},
    {"plant", "plant", {.25f, .15f, .3f, .55f, .4f, .25f, .3f, 0, 0, .05f, .1f, .5f}},
    {"plate", "plate", {0, 0, .6f, 0, .6f, 0, 0, 0, 0, 0, 0, 0}},
    {"pool", "pool table", {0, 0, 0, .1f, 0, 0, 0, 0, 0, .15f, 0, 0}},
    {"pot", "pot", {0, 0, .7f, .1f, .05f, 0, 0, 0, 0, .05f, 0, .1f}},
    {"rug", "rug", {.4f, .2f, .2f, .6f, .4f, .3f, .3f, .05f, 0, 0, 0, .4f}},
    {"scale", "scale", {.05f, .6f, .1f, 0, 0, 0, 0, .05f, 0, 0, 0, 0}},
    {"sconce", "sconce", {.2f, .3f, .05f, .2f, .2f, .4f, .05f, 0, 0, 0, .4f, .3f}},
    {"screen", "screen", {.2f, 0, 0, .3f, 0, 0, .5f, 0, 0, 0, 0, 0}},
    {"shampoo", "shampoo", {0, .75f, 0, 0, 0, 0, 0, .05f, 0, 0, 0, 0}},
    {"shoe", "shoe", {.3f, 0, 0, .05f, 0, .2f, 0, .1f, .5f, .1f, 0, .5f}},
    {"sign", "sign", {0, 0, .05f, 0, 0, .1f, .1f, 0, 0, .2f, 0, .2f}},
    {"sink", "sink", {0, .95f, .9f, 0, 0, 0, 0, .5f, 0, .1f, 0, 0}},
    {"skylight", "skylight", {.05f, .1f, .1f, .15f, .05f, .15f, 0, 0, 0, 0, .3f, .1f}},
    {"soap", "soap", {0, .7f, .3f, 0, 0, 0, 0, .2f, 0, 0, 0, 0}},
    {"sofa", "sofa", {.05f, 0, 0, .95f, 0, 0, .1f, 0, 0, 0, 0, .05f}},
    {"statue", "statue", {0, 0, 0, .15f, .1f, .1f, .05f, 0, 0, 0, .1f, .2f}},
    {"stool", "stool", {0, .1f, .5f, .05f, .1f, 0, .05f, .1f, 0, .2f, 0, 0}},
    {"stove", "stove", {0, 0, .9f, 0, 0, 0, 0, 0, 0, 0, 0, 0}},
    {"teapot", "teapot", {0, 0, .35f, 0, .15f, 0, 0, 0, 0, 0, 0, 0}},
    {"telephone", "telephone", {.1f, 0, .15f, .15f, 0, .1f, .3f, 0, 0, 0, 0, .1f}},
    {"tissue", "tissue box", {.3f, .4f, 0, .2f, 0, 0, .1f, 0, 0, 0, 0, 0}},
    {"toilet", "toilet", {0, .97f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}},
    {"toiletbrush", "toilet brush", {0, .6f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}},
    {"toiletpaper", "toilet paper", {0, .85f, 0, 0, 0, 0, 0, 0, .05f, 0, 0, 0}},
    {"towel", "towel", {.05f, .9f, .3f, 0, 0, 0, 0, .3f, .1f, 0, 0, 0}},
    {"toy", "toy", {.25f, .05f, 0, .15f, 0, 0, 0, 0, .1f, .1f, 0, 0}},
    {"trashcan", "trash can", {.2f, .5f, .7f, .1f, .05f, 0, .4f, .2f, 0, .3f, 0, 0}},
    {"tv", "tv", {.4f, 0, .1f, .8f, 0, 0, .1f, 0, 0, 0, 0, 0}},
    {"vase", "vase", {.1f, .05f, .2f, .4f, .45f, .15f, .05f, 0, 0, 0, .05f, .3f}},
    {"wardrobe", "wardrobe", {.5f, 0, 0, 0, 0, .05f, 0, 0, .3f, 0, 0, .05f}},
    {"washingmachine", "washing machine", {0, .1f, .1f, 0, 0, 0, 0, .95f, 0, .2f, 0, 0}},
    {"watercooler", "water cooler", {0, 0, .15f, 0, 0, .05f, .15f, 0, 0, .05f, 0, 0}},
    // Not CVDN targets: more of what is in view.
    {"chair", "chair", {.3f, 0, .5f, .4f, .95f, .1f, .9f, 0, 0, .05f, 0, .2f}},
    {"table", "table", {.2f, 0, .6f, .7f, .95f, .1f, .3f, .1f, 0, .2f, 0, .3f}},
    {"cabinet", "cabinet", {.2f, .7f, .95f, .2f, .3f, .1f, .3f, .6f, .2f, .4f, 0, .1f}},
    {"mirror", "mirror", {.4f, .95f, 0, .2f, .1f, .2f, 0, 0, .2f, 0, 0, .4f}},
    {"shower", "shower", {0, .8f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}},
    {"bathtub", "bathtub", {0, .5f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}},
    {"counter", "counter", {0, .5f, .95f, 0, .1f, 0, 0, .4f, 0, .1f, 0, 0}},
    {"shelf", "shelf", {.3f, .3f, .4f, .3f, .2f, .2f, .5f, .5f, .7f, .6f, 0, .2f}},
    {"car", "car", {0, 0, 0, 0, 0, 0, 0, 0, 0, .7f, 0, 0}},
    {"bicycle", "bicycle", {0, 0, 0, 0, 0, .05f, 0, 0, 0, .4f, 0, .1f}},
    {"railing", "railing", {0, 0, 0, 0, 0, .2f, 0, 0, 0, 0, .95f, .2f}},
    {"door", "door", {.3f, .3f, .2f, .2f, .1f, .6f, .2f, .2f, .2f, .4f, .3f, .9f}},
    {"window", "window", {.8f, .5f, .7f, .9f, .8f, .3f, .8f, .3f, 0, .3f, .4f, .5f}},
};
static_assert(sizeof(kObjects) / sizeof(kObjects[0]) > kNumCvdnTargets);

}  // namespace

absl::string_view RoomTypeName(RoomType type) { return kRoomNames[static_cast<int>(type)]; }

int RoomTypeIndex(absl::string_view name) {
  for (int k = 0; k < kNumRoomTypes; ++k) {
    if (name == kRoomNames[k]) return k;
  }
  return -1;
}

std::span<const ObjectKind> Objects() { return kObjects; }

int ObjectIndex(absl::string_view name) {
  static const auto* index = [] {
    auto* m = new absl::flat_hash_map<std::string, int>();
    for (size_t k = 0; k < std::size(kObjects); ++k) m->emplace(kObjects[k].name, static_cast<int>(k));
    return m;
  }();
  auto it = index->find(name);
  return it == index->end() ? -1 : it->second;
}

int InferRoomType(std::span<const int> objects) {
  if (objects.empty()) return -1;
  int best = -1;
  double best_score = -1e300;
  for (int t = 0; t < kNumRoomTypes; ++t) {
    if (t == static_cast<int>(RoomType::kStairwell)) continue;  // told by stairs, not objects
    double score = 0;
    for (int o : objects) score += std::log(0.02 + kObjects[o].affinity[t]);
    if (score > best_score) best_score = score, best = t;
  }
  return best;
}

}  // namespace navchat::sim
