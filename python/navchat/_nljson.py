"""JSON text exactly as navchat's C++ writes it (nlohmann::json's dump, and protobuf's MessageToJsonString
read back into nlohmann::json), so that `python -m navchat eval` writes `navchat eval`'s files byte for
byte: object keys sorted, no spaces (or dump(2)'s indentation), strings escaped as nlohmann escapes them,
and doubles in nlohmann's Grisu2 form (to_chars.hpp, ported below: not always Python's repr)."""
import base64
import struct

from google.protobuf.descriptor import FieldDescriptor as FD

__all__ = ["dumps", "format_double", "proto_json"]

_M64 = (1 << 64) - 1


def _cached_powers():
    """nlohmann's kCachedPowers: 10^k for k = -300, -292, ..., 324 as normalised 64-bit significands
    (rounded to nearest) with their binary exponents."""
    out = []
    for k in range(-300, 325, 8):
        num, den = (10 ** k, 1) if k >= 0 else (1, 10 ** -k)
        e = num.bit_length() - den.bit_length() - 64
        while True:  # f = round(10^k / 2^e) with 2^63 <= f < 2^64
            f = (num << -e) // den if e < 0 else num // (den << e)
            if f >= 1 << 64:
                e += 1
            elif f < 1 << 63:
                e -= 1
            else:
                break
        n2, d2 = (num << -e, den) if e < 0 else (num, den << e)
        if 2 * (n2 - f * d2) >= d2:
            f += 1
        if f == 1 << 64:
            f, e = 1 << 63, e + 1
        out.append((f, e, k))
    return out


_POWERS = _cached_powers()


def _mul(xf, xe, yf, ye):
    return ((xf * yf + (1 << 63)) >> 64) & _M64, xe + ye + 64


def _normalize(f, e):
    shift = 64 - f.bit_length()
    return f << shift, e - shift


def _boundaries(value):
    bits = struct.unpack("<Q", struct.pack("<d", value))[0]
    E, F = bits >> 52, bits & ((1 << 52) - 1)
    if E == 0:
        vf, ve = F, 1 - 1075
    else:
        vf, ve = F + (1 << 52), E - 1075
    closer = F == 0 and E > 1
    pf, pe = 2 * vf + 1, ve - 1
    mf, me = (4 * vf - 1, ve - 2) if closer else (2 * vf - 1, ve - 1)
    wpf, wpe = _normalize(pf, pe)
    wmf, wme = mf << (me - wpe), wpe
    return _normalize(vf, ve), (wmf, wme), (wpf, wpe)


def _grisu2(value):
    (vf, ve), (mmf, mme), (mpf, mpe) = _boundaries(value)
    f = -60 - mpe - 1
    q = abs(f * 78913) >> 18  # C++'s division truncates towards zero
    k = (q if f * 78913 >= 0 else -q) + (1 if f > 0 else 0)
    cf, ce, ck = _POWERS[(300 + k + 7) // 8]
    wf, we = _mul(vf, ve, cf, ce)
    wmf, _ = _mul(mmf, mme, cf, ce)
    wpf, wpe = _mul(mpf, mpe, cf, ce)
    m_minus, m_plus = wmf + 1, wpf - 1
    decimal_exponent = -ck
    # grisu2_digit_gen
    delta = (m_plus - m_minus) & _M64
    dist = (m_plus - wf) & _M64
    one_e = -wpe
    one_f = 1 << one_e
    p1 = m_plus >> one_e
    p2 = m_plus & (one_f - 1)
    digits = []
    pow10, kk = 1, 1
    for kk, pow10 in ((10, 1000000000), (9, 100000000), (8, 10000000), (7, 1000000), (6, 100000), (5, 10000),
                      (4, 1000), (3, 100), (2, 10), (1, 1)):
        if p1 >= pow10:
            break
    n = kk
    while n > 0:
        d, p1 = divmod(p1, pow10)
        digits.append(d)
        n -= 1
        rest = (p1 << one_e) + p2
        if rest <= delta:
            decimal_exponent += n
            _round(digits, dist, delta, rest, pow10 << one_e)
            return digits, decimal_exponent
        pow10 //= 10
    m = 0
    while True:
        p2 *= 10
        digits.append(p2 >> one_e)
        p2 &= one_f - 1
        m += 1
        delta = (delta * 10) & _M64
        dist = (dist * 10) & _M64
        if p2 <= delta:
            break
    decimal_exponent -= m
    _round(digits, dist, delta, p2, one_f)
    return digits, decimal_exponent


def _round(digits, dist, delta, rest, ten_k):
    while rest < dist and delta - rest >= ten_k and (rest + ten_k < dist or dist - rest > rest + ten_k - dist):
        digits[-1] -= 1
        rest += ten_k


def format_double(x):
    """A double as nlohmann::json dumps it ("null" for NaN and infinities)."""
    if x != x or x in (float("inf"), float("-inf")):
        return "null"
    sign = ""
    if struct.pack("<d", x)[7] & 0x80:
        sign, x = "-", -x
    if x == 0:
        return sign + "0.0"
    digits, dec = _grisu2(x)
    buf = "".join(chr(48 + d) for d in digits)
    k, n = len(buf), len(buf) + dec
    if k <= n <= 15:
        return sign + buf + "0" * (n - k) + ".0"
    if 0 < n <= 15:
        return sign + buf[:n] + "." + buf[n:]
    if -4 < n <= 0:
        return sign + "0." + "0" * -n + buf
    e = n - 1
    mant = buf if k == 1 else buf[0] + "." + buf[1:]
    return sign + mant + "e" + ("-" if e < 0 else "+") + ("%02d" % abs(e))


class Float(float):
    """A number nlohmann holds as a double (json.hpp's number_float)."""


_ESC = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\f": "\\f", "\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _string(s):
    out = ['"']
    for ch in s:
        if ch in _ESC:
            out.append(_ESC[ch])
        elif ord(ch) < 0x20:
            out.append("\\u%04x" % ord(ch))
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def dumps(v, indent=None, _level=0):
    """nlohmann::json::dump(): dump() with indent=None, dump(2) with indent=2. Python floats are doubles;
    ints, bools, None, str, lists and dicts as JSON has them."""
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, float):
        return format_double(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = sorted(v.items(), key=lambda kv: kv[0].encode("utf-8"))
        if indent is None:
            return "{" + ",".join(_string(k) + ":" + dumps(x) for k, x in items) + "}"
        pad, inner = " " * (indent * _level), " " * (indent * (_level + 1))
        return "{\n" + ",\n".join(inner + _string(k) + ": " + dumps(x, indent, _level + 1) for k, x in items) + "\n" + pad + "}"
    if isinstance(v, (list, tuple)):
        if not v:
            return "[]"
        if indent is None:
            return "[" + ",".join(dumps(x) for x in v) + "]"
        pad, inner = " " * (indent * _level), " " * (indent * (_level + 1))
        return "[\n" + ",\n".join(inner + dumps(x, indent, _level + 1) for x in v) + "\n" + pad + "]"
    raise TypeError("cannot write %r as JSON" % (v,))


# ---- protobuf's JSON printer (C++ 3.21: SimpleDtoa / SimpleFtoa), as nlohmann reads it back ----

def _simple_dtoa(x):
    s = "%.15g" % x
    if float(s) != x:
        s = "%.17g" % x
    return s


def _simple_ftoa(x):
    s = "%.6g" % x
    if struct.unpack("<f", struct.pack("<f", float(s)))[0] != x:
        s = "%.9g" % x
    return s


def _number_text(s):
    """nlohmann's parse of a JSON number: an integer unless it has a fraction or an exponent."""
    if s in ("inf", "-inf", "nan"):
        return {"inf": "Infinity", "-inf": "-Infinity", "nan": "NaN"}[s]
    if any(c in s for c in ".eE"):
        return float(s)
    return int(s)


def _scalar(fd, v):
    t = fd.type
    if t == FD.TYPE_DOUBLE:
        return _number_text(_simple_dtoa(v))
    if t == FD.TYPE_FLOAT:
        return _number_text(_simple_ftoa(v))
    if t in (FD.TYPE_INT64, FD.TYPE_UINT64, FD.TYPE_SINT64, FD.TYPE_FIXED64, FD.TYPE_SFIXED64):
        return str(v)
    if t == FD.TYPE_ENUM:
        ev = fd.enum_type.values_by_number.get(v)
        return ev.name if ev is not None else v
    if t == FD.TYPE_BYTES:
        return base64.b64encode(v).decode("ascii")
    if t == FD.TYPE_MESSAGE:
        return proto_json(v)
    return v  # bool, string, 32-bit integers


def proto_json(msg):
    """A message as C++ MessageToJsonString(preserve_proto_field_names) prints it and nlohmann::json
    parses that text: present fields only, 64-bit integers as strings, enums by name, doubles and floats
    through protobuf's shortest forms (an integral double becomes a JSON integer)."""
    out = {}
    for fd, v in msg.ListFields():
        if fd.label == FD.LABEL_REPEATED:
            out[fd.name] = [_scalar(fd, x) for x in v]
        else:
            out[fd.name] = _scalar(fd, v)
    return out
