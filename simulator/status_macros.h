// RETURN_IF_ERROR / ASSIGN_OR_RETURN for absl::Status, which Debian's Abseil (20220623) lacks.
#ifndef NAVCHAT_SIMULATOR_STATUS_MACROS_H_
#define NAVCHAT_SIMULATOR_STATUS_MACROS_H_

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define NAVCHAT_CONCAT_INNER_(a, b) a##b
#define NAVCHAT_CONCAT_(a, b) NAVCHAT_CONCAT_INNER_(a, b)

// Returns the status from the enclosing function if `expr` is not OK.
#define RETURN_IF_ERROR(expr)                          \
  do {                                                 \
    ::absl::Status navchat_status_ = (expr);           \
    if (!navchat_status_.ok()) return navchat_status_; \
  } while (false)

// `lhs` = value of the StatusOr `expr`, or returns its status from the enclosing function.
#define ASSIGN_OR_RETURN(lhs, expr) \
  NAVCHAT_ASSIGN_OR_RETURN_IMPL_(NAVCHAT_CONCAT_(navchat_statusor_, __LINE__), lhs, expr)
#define NAVCHAT_ASSIGN_OR_RETURN_IMPL_(var, lhs, expr) \
  auto var = (expr);                                   \
  if (!var.ok()) return std::move(var).status();       \
  lhs = std::move(var).value()

#endif  // NAVCHAT_SIMULATOR_STATUS_MACROS_H_
