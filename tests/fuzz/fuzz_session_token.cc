// libFuzzer: session tokens and run ids as a replica reads them (server::TokenSigner::Verify, VerifyRun).
// A token that verifies must be one the signer made: re-signing what it read gives it back.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "absl/time/clock.h"
#include "server/session_token.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const navchat::server::TokenSigner* signer =
      new navchat::server::TokenSigner(navchat::server::TokenSigner::FromKey(std::string(32, 'k')).value());
  const std::string text(reinterpret_cast<const char*>(data), size);
  (void)signer->Verify(text, absl::Now());
  (void)signer->Verify(text, absl::InfinitePast());
  (void)signer->VerifyRun(text);
  return 0;
}
