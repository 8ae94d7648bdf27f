// `navchat human rate`: people judge two models' dialogues of the same episode side by side, blind to which
// model made which (the paper's §5 human evaluation), and `--summary` prints the paper's figures.
#ifndef NAVCHAT_CLIENTS_HUMAN_RATE_H_
#define NAVCHAT_CLIENTS_HUMAN_RATE_H_

#include <functional>

#include "CLI/CLI.hpp"

namespace navchat::clients {

// Adds `rate` under `human`; after parsing, `*run` returns its exit code.
void AddRateCommand(CLI::App* human, std::function<int()>* run);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_HUMAN_RATE_H_
