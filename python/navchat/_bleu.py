"""CVDN tokenisation and corpus BLEU exactly as simulator/bleu.cc computes them (the evaluation's BLEU of
questions and answers): bytes, not characters, as the C++ does."""
import math
from collections import Counter

_SPACE = b" \t\n\v\f\r"
_PUNCT = set(b"!\"#$%&'()*+,-./:;<=>?@[\\]^_`{|}~")


def _word(c):
    return (48 <= c <= 57) or (65 <= c <= 90) or (97 <= c <= 122) or c == 95


def split_sentence(sentence):
    """simulator/bleu.h SplitSentence: runs of ASCII word / non-word bytes, stripped, lowercased;
    a piece all of punctuation (not all dots) split into single characters."""
    s = sentence.encode("utf-8") if isinstance(sentence, str) else sentence
    s = s.strip(_SPACE)
    out, i = [], 0
    while i < len(s):
        word = _word(s[i])
        j = i
        while j < len(s) and _word(s[j]) == word:
            j += 1
        piece = s[i:j].strip(_SPACE).lower()
        i = j
        if not piece:
            continue
        if all(c in _PUNCT for c in piece) and not all(c == 46 for c in piece):
            out.extend(bytes([c]) for c in piece)
        else:
            out.append(piece)
    return out


def _ngrams(tokens, max_order):
    c = Counter()
    for order in range(1, max_order + 1):
        for i in range(len(tokens) - order + 1):
            c[tuple(tokens[i:i + order])] += 1
    return c


def corpus_bleu(hypotheses, references, max_order=4, smooth=True):
    """Corpus BLEU (compute_bleu): the same sums in the same order as simulator/bleu.cc."""
    matches, possible = [0] * max_order, [0] * max_order
    hyp_len = ref_len = 0
    for hyp, refs in zip(hypotheses, references):
        merged = Counter()
        shortest = 0
        for k, ref in enumerate(refs):
            shortest = len(ref) if k == 0 else min(shortest, len(ref))
            for g, n in _ngrams(ref, max_order).items():
                merged[g] = max(merged[g], n)
        ref_len += shortest
        hyp_len += len(hyp)
        for g, n in _ngrams(hyp, max_order).items():
            if g in merged:
                matches[len(g) - 1] += min(n, merged[g])
        for order in range(1, max_order + 1):
            p = len(hyp) - order + 1
            if p > 0:
                possible[order - 1] += p
    precisions = [0.0] * max_order
    for k in range(max_order):
        if smooth:
            precisions[k] = (matches[k] + 1.0) / (possible[k] + 1.0)
        elif possible[k] > 0:
            precisions[k] = matches[k] / possible[k]
    geo = 0.0
    if min(precisions) > 0:
        log_sum = 0.0
        for p in precisions:
            log_sum += math.log(p) / max_order
        geo = math.exp(log_sum)
    ratio = hyp_len / ref_len if ref_len > 0 else 0.0
    bp = 1.0 if ratio > 1.0 else (math.exp(1.0 - 1.0 / ratio) if ratio > 0.0 else 0.0)
    return geo * bp
