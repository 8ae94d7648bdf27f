"""navchat's errors: every failed call is a `navchat.Error` naming the RPC, the gRPC code and, where
the server's message names one, the request field."""
import re

import grpc

__all__ = ["Error", "field_of", "from_rpc_error"]

# Prefixes the services put before the part that names a field ("Rollout: simulator: ...").
_PREFIX = re.compile(r"^(?:[A-Z][A-Za-z]+|simulator|coordinator|navigator|guide): ")
_FIELD = re.compile(r"^((?:--)?[a-z_][a-z0-9_]*(?:\[\d+\])?(?:\.[a-z_][a-z0-9_]*(?:\[\d+\])?)*)(?::| =| is )")


def field_of(message):
    """The request field a navchat error message names first ("Rollout: max_actions = 0, ..." ->
    "max_actions"; "options.branches: 9, expected 1..4" -> "options.branches"), or None."""
    rest = message or ""
    while True:
        m = _PREFIX.match(rest)
        if not m:
            break
        rest = rest[m.end():]
    m = _FIELD.match(rest)
    return m.group(1) if m else None


class Error(Exception):
    """A navchat call that failed: `rpc` ("Simulator.Act", "Navigator.Rollout", ...), `code`
    (a grpc.StatusCode), `details` (the server's message), `field` (the request field it names, or
    None) and, for a batch, `item` (the index of the failed item)."""

    def __init__(self, rpc, code, details, field=None, item=None):
        self.rpc, self.code, self.details, self.item = rpc, code, details, item
        self.field = field if field is not None else field_of(details)
        where = rpc if item is None else "%s[%d]" % (rpc, item)
        name = code.name if isinstance(code, grpc.StatusCode) else str(code)
        text = "%s: %s: %s" % (where, name, details)
        if self.field:
            text += " (field %s)" % self.field
        super().__init__(text)


_CODES = {c.value[0]: c for c in grpc.StatusCode}


def code_of(number):
    """grpc.StatusCode for a google.rpc.Code number (ActResult.code, PlayResponse.code)."""
    return _CODES.get(number, grpc.StatusCode.UNKNOWN)


def from_rpc_error(rpc, e):
    """A grpc.RpcError from a call of `rpc` as a navchat.Error."""
    return Error(rpc, e.code(), e.details() or "")
