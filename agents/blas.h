// Which BLAS the learned agents' matrix products run on, for the logs: OpenBLAS picks its kernels once,
// as it loads, from the CPU's model or OPENBLAS_CORETYPE, and an AVX2 kernel on an AVX-512 machine (or
// the reverse) changes the agents' speed severalfold.
#ifndef NAVCHAT_AGENTS_BLAS_H_
#define NAVCHAT_AGENTS_BLAS_H_

#include <string>

namespace navchat::agents {

// "OpenBLAS, Haswell kernels", or "not OpenBLAS" when the process's BLAS is another.
std::string BlasDescription();

}  // namespace navchat::agents

#endif  // NAVCHAT_AGENTS_BLAS_H_
