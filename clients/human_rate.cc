#include "clients/human_rate.h"

namespace navchat::clients {

void AddRateCommand(CLI::App* human, std::function<int()>* run) {
  // Being built (issue #25 item 7): registers nothing yet.
  (void)human;
  (void)run;
}

}  // namespace navchat::clients
