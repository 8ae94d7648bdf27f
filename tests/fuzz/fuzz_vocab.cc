// libFuzzer: a checkpoint's vocabulary file (agents::Vocab::Load), written to a file as a checkpoint holds it.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "agents/tokenizer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = [] {
    char name[] = "/tmp/navchat_fuzz_vocab.XXXXXX";
    const int fd = mkstemp(name);
    if (fd >= 0) close(fd);
    return std::string(name);
  }();
  FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  auto vocab = navchat::agents::Vocab::Load(path);
  if (vocab.ok()) {
    const std::vector<int> ids = vocab->Words("where is the kitchen ? go left past the sofa");
    (void)vocab->DecodeWords(ids);
    (void)vocab->DecodeHistory(ids);
  }
  return 0;
}
