#include "simulator/scripted.h"

#include <cmath>
#include <numbers>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "simulator/catalogue.h"

namespace navchat::sim {
namespace {

uint64_t Hash(uint64_t h, uint64_t v) {
  h ^= v + 0x9E3779B97F4A7C15ull + (h << 6) + (h >> 2);
  h = (h ^ (h >> 30)) * 0xBF58476D1CE4E5B9ull;
  return h ^ (h >> 27);
}
uint64_t HashText(uint64_t h, absl::string_view s) {
  for (char c : s) h = Hash(h, static_cast<unsigned char>(c));
  return h;
}

// Picks one of `options` with hash `h` (and advances it).
template <size_t N>
const char* Pick(uint64_t& h, const char* const (&options)[N]) {
  h = Hash(h, N);
  return options[h % N];
}


// Relative angle in (-pi, pi], positive to the right.
double Wrap(double a) {
  while (a > std::numbers::pi) a -= 2 * std::numbers::pi;
  while (a <= -std::numbers::pi) a += 2 * std::numbers::pi;
  return a;
}

constexpr double kDeg = std::numbers::pi / 180;

std::string TurnPhrase(double rel, uint64_t& h) {
  const double a = std::abs(rel);
  if (a < 35 * kDeg) {
    static const char* const kAhead[] = {"go straight ahead", "head forward", "keep going straight", "go forward"};
    return Pick(h, kAhead);
  }
  if (a > 140 * kDeg) {
    static const char* const kBack[] = {"turn around", "turn back the way you came", "go back behind you"};
    return Pick(h, kBack);
  }
  const char* side = rel > 0 ? "right" : "left";
  static const char* const kTurn[] = {"turn %s", "go to your %s", "head %s", "take a %s"};
  std::string t = Pick(h, kTurn);
  return t.replace(t.find("%s"), 2, side);
}

bool Contains(std::span<const int> xs, int x) { return std::find(xs.begin(), xs.end(), x) != xs.end(); }

std::string Capitalised(std::string s) {
  if (!s.empty() && s[0] >= 'a' && s[0] <= 'z') s[0] = static_cast<char>(s[0] - 'a' + 'A');
  return s;
}

// Sentences joined with ". ", each capitalised, a full stop at the end.
std::string Sentences(const std::vector<std::string>& parts) {
  std::vector<std::string> caps;
  for (const std::string& p : parts) caps.push_back(Capitalised(p));
  return absl::StrJoin(caps, ". ") + ".";
}

// Objects of the viewpoint's room, in catalogue order.
std::vector<std::string> RoomObjects(const Scene& scene, int viewpoint) {
  std::vector<std::string> out;
  const int room = scene.viewpoint(viewpoint).room;
  if (room < 0) return out;
  for (const ObjectPlacement& o : scene.objects()) {
    if (Contains(o.rooms, room)) out.push_back(o.category);
  }
  return out;
}

}  // namespace

std::string RoomWords(const Scene& scene, int viewpoint) {
  const int room = scene.viewpoint(viewpoint).room;
  if (room < 0 || scene.rooms()[room].category.empty()) return "room";
  return scene.rooms()[room].category;
}

std::string ObjectWords(absl::string_view category) {
  const int k = ObjectIndex(category);
  return k < 0 ? std::string(category) : std::string(Objects()[k].words);
}

std::string ScriptedGuide::Answer(const Scene& scene, int viewpoint, double heading, std::span<const int> path,
                                  absl::string_view target, std::span<const int> end_viewpoints,
                                  absl::string_view question) const {
  uint64_t h = HashText(Hash(Hash(seed_, viewpoint), static_cast<uint64_t>(std::lround(heading * 1000))), question);
  const std::string t = ObjectWords(target);
  const int floor = scene.viewpoint(viewpoint).floor;
  std::vector<std::string> parts;
  // A direct answer to the question first.
  if (question.find("upstairs") != absl::string_view::npos || question.find("downstairs") != absl::string_view::npos ||
      question.find("floor") != absl::string_view::npos) {
    int goal_floor = floor;
    if (!end_viewpoints.empty()) goal_floor = scene.viewpoint(end_viewpoints[0]).floor;
    if (goal_floor > floor) parts.push_back(Pick(h, {"yes, it's upstairs", "yes, you need to go up a floor"}));
    else if (goal_floor < floor) parts.push_back(Pick(h, {"no, it's downstairs", "no, go down a floor"}));
    else parts.push_back(Pick(h, {"no, it's on this floor", "it's on this level"}));
  }
  if (Contains(end_viewpoints, viewpoint) || path.size() <= 1) {
    static const char* const kThere[] = {"you're in the right %r, the %t is here",
                                         "this is the %r with the %t, you made it",
                                         "you found it, the %t is in this %r",
                                         "stop here, the %t is in this %r"};
    std::string s = Pick(h, kThere);
    s.replace(s.find("%t"), 2, t);
    s.replace(s.find("%r"), 2, RoomWords(scene, viewpoint));
    parts.push_back(s);
    return Sentences(parts);
  }
  const bool near = Contains(end_viewpoints, path.back());
  if (question.find("in this room") != absl::string_view::npos) {
    parts.push_back(Pick(h, {"no, it's not in this room", "no", "not this one"}));
  } else if (question.find("close") != absl::string_view::npos) {
    parts.push_back(near ? Pick(h, {"yes, you're close", "almost there"}) : Pick(h, {"not yet", "no, it's still a way off"}));
  }
  std::vector<std::string> steps;
  const double first = Wrap(HeadingTo(scene, path[0], path[1]) - heading);
  if (question.find("left or right") != absl::string_view::npos) {
    if (std::abs(first) < 35 * kDeg) {
      parts.push_back("neither, go straight ahead");
    } else {
      parts.push_back(std::abs(first) > 140 * kDeg ? "behind you" : first > 0 ? "right" : "left");
      steps.push_back(TurnPhrase(first, h));
    }
  } else {
    steps.push_back(TurnPhrase(first, h));
  }
  bool changes_room = false;
  std::string passed;  // one object passed on the way, not the target
  for (size_t i = 1; i < path.size(); ++i) {
    const Viewpoint &a = scene.viewpoint(path[i - 1]), &b = scene.viewpoint(path[i]);
    if (i >= 2) {
      const double bend = Wrap(HeadingTo(scene, path[i - 1], path[i]) - HeadingTo(scene, path[i - 2], path[i - 1]));
      if (std::abs(bend) > 60 * kDeg && std::abs(b.position.z() - a.position.z()) < 1.0) {
        steps.push_back(absl::StrCat("then turn ", bend > 0 ? "right" : "left"));
      }
    }
    const double dz = b.position.z() - a.position.z();
    if (dz > 1.0) {
      steps.push_back(Pick(h, {"go up the stairs", "take the stairs up", "head upstairs"}));
    } else if (dz < -1.0) {
      steps.push_back(Pick(h, {"go down the stairs", "take the stairs down", "head downstairs"}));
    } else if (a.room != b.room && b.room >= 0) {
      std::string s = Pick(h, {"go into the %r", "go through the door into the %r", "enter the %r",
                               "walk into the %r"});
      s.replace(s.find("%r"), 2, RoomWords(scene, path[i]));
      steps.push_back(s);
    }
    changes_room |= std::abs(dz) > 1.0 || (a.room != b.room && b.room >= 0);
    if (passed.empty() && !Contains(end_viewpoints, path[i])) {
      for (const std::string& o : RoomObjects(scene, path[i])) {
        if (o != target && ObjectIndex(o) >= 0 && ObjectIndex(o) < kNumCvdnTargets && Hash(h, i) % 3 == 0) {
          passed = ObjectWords(o);
          break;
        }
      }
    }
  }
  if (!changes_room) {
    std::string s = Pick(h, {"keep going through the %r", "walk along the %r", "stay in the %r"});
    s.replace(s.find("%r"), 2, RoomWords(scene, path[0]));
    steps.push_back(s);
  }
  if (!passed.empty()) steps.push_back(absl::StrCat(Pick(h, {"past the ", "go by the ", "you'll pass the "}), passed));
  if (near) {
    std::string s = Pick(h, {"the %t is in the %r there", "you'll find the %t in that %r", "the %r there has the %t"});
    s.replace(s.find("%t"), 2, t);
    s.replace(s.find("%r"), 2, RoomWords(scene, path.back()));
    steps.push_back(s);
  } else {
    steps.push_back(Pick(h, {"and keep going", "then ask me again", "and continue from there"}));
  }
  parts.push_back(absl::StrJoin(steps, ", "));
  return Sentences(parts);
}

std::string ScriptedQuestioner::Ask(const Scene& scene, int viewpoint, int view_index, absl::string_view target,
                                    int turn) const {
  uint64_t h = Hash(Hash(Hash(seed_, viewpoint), view_index), turn);
  const std::string t = ObjectWords(target);
  std::vector<std::string> options = {absl::StrCat("which way should I go to find the ", t, "?"),
                                      "where should I go now?", "should I go left or right?",
                                      absl::StrCat("is the ", t, " in this room?")};
  if (turn == 0) options.push_back(absl::StrCat("where is the ", t, "?"));
  if (scene.num_floors() > 1) {
    options.push_back(absl::StrCat("is the ", t, " upstairs?"));
    if (scene.viewpoint(viewpoint).floor > 0) options.push_back(absl::StrCat("should I go downstairs for the ", t, "?"));
  }
  for (const NavigableEntry& e : scene.Navigable(viewpoint, view_index)) {
    if (scene.viewpoint(e.viewpoint).room != scene.viewpoint(viewpoint).room && RoomWords(scene, e.viewpoint) != "room") {
      options.push_back(absl::StrCat("should I go into the ", RoomWords(scene, e.viewpoint), " ahead?"));
      break;
    }
  }
  std::vector<std::string> here;
  for (const std::string& o : RoomObjects(scene, viewpoint)) {
    if (ObjectIndex(o) >= 0 && ObjectIndex(o) < kNumCvdnTargets && o != target) here.push_back(o);
  }
  if (!here.empty()) {
    options.push_back(absl::StrCat("I see a ", ObjectWords(here[Hash(h, 7) % here.size()]), ", am I close?"));
  }
  h = Hash(h, options.size());
  return Capitalised(options[h % options.size()]);
}

}  // namespace navchat::sim
