// `navchat human guide|navigator|web|export`: people as players (clients/human.h, human_web.h).
#ifndef NAVCHAT_CLIENTS_HUMAN_COMMANDS_H_
#define NAVCHAT_CLIENTS_HUMAN_COMMANDS_H_

#include <functional>

#include "CLI/CLI.hpp"

namespace navchat::clients {

// Adds `human` and its subcommands; after parsing, `*run` returns the exit code of the one chosen.
void AddHumanCommands(CLI::App& app, std::function<int()>* run);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_HUMAN_COMMANDS_H_
