"""Corpus BLEU-4 by NLTK on pre-tokenised pairs, smoothed as the reference's compute_bleu(smooth=True).

Usage: nltk_bleu.py PAIRS.json, where PAIRS.json is [[hypothesis_tokens, reference_tokens], ...].
Prints the score. NLTK's method2 leaves unigrams unsmoothed; this adds one to every order.
"""
import json
import sys
from fractions import Fraction

from nltk.translate.bleu_score import corpus_bleu


def add_one_every_order(p_n, *args, **kwargs):
    return [Fraction(p.numerator + 1, p.denominator + 1, _normalize=False) for p in p_n]


def main():
    with open(sys.argv[1]) as f:
        pairs = json.load(f)
    hyps = [h for h, _ in pairs]
    refs = [[r] for _, r in pairs]
    print(repr(corpus_bleu(refs, hyps, smoothing_function=add_one_every_order)))


if __name__ == "__main__":
    main()
