#include "agents/blas.h"

#include <dlfcn.h>

namespace navchat::agents {

std::string BlasDescription() {
  // Through the process's symbols: libtorch links whichever libblas.so.3 the system chose.
  auto corename = reinterpret_cast<char* (*)()>(dlsym(RTLD_DEFAULT, "openblas_get_corename"));
  const char* name = corename != nullptr ? corename() : nullptr;
  return name != nullptr ? std::string("OpenBLAS, ") + name + " kernels" : "not OpenBLAS";
}

}  // namespace navchat::agents
