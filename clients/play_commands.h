// `navchat eval`, `navchat replay` and `navchat up` (`navchat demo`: clients/demo.h).
#ifndef NAVCHAT_CLIENTS_PLAY_COMMANDS_H_
#define NAVCHAT_CLIENTS_PLAY_COMMANDS_H_

#include <functional>

#include "CLI/CLI.hpp"

namespace navchat::clients {

// Adds the subcommands to `app`; after parsing, `*run` returns the exit code of the one chosen (or is
// left empty when none of them was).
void AddPlayCommands(CLI::App& app, std::function<int()>* run);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_PLAY_COMMANDS_H_
