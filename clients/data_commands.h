// `navchat data fetch|verify`: the real data root (Matterport3D graphs, CVDN annotations, NDH val_seen) from
// its upstream repositories at pinned commits, each file checked against the sha256 manifest built into
// navchat (clients/data_manifest.json, docs/data.md). The data itself never enters this repository.
#ifndef NAVCHAT_CLIENTS_DATA_COMMANDS_H_
#define NAVCHAT_CLIENTS_DATA_COMMANDS_H_

#include <functional>
#include <string>

namespace CLI {
class App;
}  // namespace CLI

namespace navchat::clients {

// Adds `data` and its subcommands; after parsing, `*run` returns the exit code of the one chosen.
void AddDataCommands(CLI::App& app, std::function<int()>* run);

// The one line a real-data test prints when DIR holds no data: how to fetch it and point the tests at it.
std::string DataMissingHint(const std::string& dir);

}  // namespace navchat::clients

#endif  // NAVCHAT_CLIENTS_DATA_COMMANDS_H_
