// `navchat demo`: the built-in world (or the real houses) end to end — generate, train a navigator, launch
// the four processes, evaluate on the unseen houses — and the story of its figures.
#ifndef NAVCHAT_CLIENTS_DEMO_H_
#define NAVCHAT_CLIENTS_DEMO_H_

#include <functional>

#include "CLI/CLI.hpp"

namespace navchat::clients {

// Adds `demo`; after parsing, `*run` returns its exit code.
void AddDemoCommand(CLI::App& app, std::function<int()>* run);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_DEMO_H_
