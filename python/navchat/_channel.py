"""Channels, credentials and calls shared by the clients and the servers of the package."""
import json
import os

import grpc

from navchat.errors import Error, from_rpc_error

# Messages of up to 64 MiB either way (a Rollout of 80 actions with their observations, a long game record).
CHANNEL_OPTIONS = [("grpc.max_receive_message_length", 64 << 20), ("grpc.max_send_message_length", 64 << 20)]


def read_token(token=None, token_file=None, role=None):
    """A bearer token: `token` itself, else `token_file`'s text, or, when that file is `navchat up`'s
    tokens.json, its `role` entry. ValueError naming the file and role when it has none."""
    if token:
        return token
    if not token_file:
        return ""
    with open(token_file) as f:
        text = f.read()
    try:
        parsed = json.loads(text)
    except ValueError:
        return text.strip()
    if isinstance(parsed, dict):
        if role is None or role not in parsed:
            raise ValueError("%s: a tokens file without a %r token (it has %s)" % (token_file, role, ", ".join(sorted(parsed))))
        return parsed[role]
    if isinstance(parsed, str):
        return parsed
    raise ValueError("%s: neither a token nor a tokens.json object" % token_file)


def _read(path, what):
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise ValueError("%s %s: cannot read (%s)" % (what, path, e.strerror)) from None


def make_channel(address, tls_ca=None, tls_cert=None, tls_key=None):
    """A channel to `address` ("host:port"): plaintext, or TLS with `tls_ca` (and a client certificate
    for mutual TLS). ValueError naming what is wrong with the arguments."""
    if not address or ":" not in address:
        raise ValueError("address %r: expected HOST:PORT" % (address,))
    if bool(tls_cert) != bool(tls_key):
        raise ValueError("tls_cert and tls_key: give both or neither")
    if tls_ca or tls_cert:
        creds = grpc.ssl_channel_credentials(
            root_certificates=_read(tls_ca, "tls_ca") if tls_ca else None,
            private_key=_read(tls_key, "tls_key") if tls_key else None,
            certificate_chain=_read(tls_cert, "tls_cert") if tls_cert else None)
        return grpc.secure_channel(address, creds, options=CHANNEL_OPTIONS)
    return grpc.insecure_channel(address, options=CHANNEL_OPTIONS)


def server_credentials(tls_cert=None, tls_key=None, tls_client_ca=None):
    """Server credentials for TLS (and mutual TLS with `tls_client_ca`), or None for plaintext."""
    if not tls_cert and not tls_key:
        if tls_client_ca:
            raise ValueError("tls_client_ca needs tls_cert and tls_key")
        return None
    if not (tls_cert and tls_key):
        raise ValueError("tls_cert and tls_key: give both or neither")
    return grpc.ssl_server_credentials(
        [(_read(tls_key, "tls_key"), _read(tls_cert, "tls_cert"))],
        root_certificates=_read(tls_client_ca, "tls_client_ca") if tls_client_ca else None,
        require_client_auth=bool(tls_client_ca))


def metadata(token, client_held=False):
    md = [("authorization", "Bearer " + token)] if token else []
    if client_held:
        md.append(("navchat-client-held", "1"))
    return tuple(md)


def call(rpc, method, request, md, timeout):
    """`method(request)` with metadata and deadline; a failure is a navchat.Error naming `rpc`."""
    try:
        return method(request, metadata=md, timeout=timeout)
    except grpc.RpcError as e:
        raise from_rpc_error(rpc, e) from None


def all_pages(page, field):
    """The items of a paged list RPC: `page(token)` answers one page ("" first); `field` names its items."""
    out, token = [], ""
    while True:
        r = page(token)
        out.extend(getattr(r, field))
        token = r.next_page_token
        if not token:
            return out


__all__ = ["read_token", "make_channel", "server_credentials", "metadata", "call", "all_pages", "Error"]
