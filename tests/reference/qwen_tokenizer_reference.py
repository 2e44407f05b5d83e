"""A small, independent Qwen byte-level BPE encoder over a Hugging Face tokenizer.json, written from
the tokenizer.json format and the behaviour described in tests/data/tokenizer-qwen3/README.md, not
from loopvla's C++ tokenizer.

    text -> cut out the added tokens (literal, case-sensitive, leftmost-longest)
         -> each remaining piece: NFC, split by the pre-tokenizer regex (first alternative wins),
            UTF-8 bytes mapped to GPT-2's byte-level alphabet, BPE by merge rank -> vocabulary ids

Python's `regex` module (Debian python3-regex) supplies \\p{L}/\\p{N}. The pattern's \\s is
rewritten to \\p{White_Space}, because that is Oniguruma's meaning (U+0085 yes, U+FEFF and
U+001C..U+001F no) and Python's \\s differs on the last ones.

Usage:
    python3 qwen_tokenizer_reference.py TOKENIZER_DIR --text "..."     (prints ids, comma-separated)
    python3 qwen_tokenizer_reference.py TOKENIZER_DIR --check           (every case in cases.jsonl)
"""
import argparse
import json
import os
import sys
import unicodedata

import regex


def byte_alphabet():
    """GPT-2's bytes_to_unicode: printable Latin-1 bytes map to themselves, the rest to U+0100 up."""
    kept = list(range(ord("!"), ord("~") + 1)) + list(range(0xA1, 0xAD)) + list(range(0xAE, 0x100))
    table, extra = {}, 0
    for b in range(256):
        if b in kept:
            table[b] = chr(b)
        else:
            table[b] = chr(256 + extra)
            extra += 1
    return table


def oniguruma_pattern(pattern):
    """\\s / \\S as Unicode White_Space, inside and outside character classes."""
    return pattern.replace("\\s", "\\p{White_Space}").replace("\\S", "\\P{White_Space}")


class QwenTokenizer:
    def __init__(self, tokenizer_json_path):
        with open(tokenizer_json_path, encoding="utf-8") as f:
            spec = json.load(f)
        model = spec["model"]
        if model.get("type") != "BPE":
            raise ValueError(f"{tokenizer_json_path}: model.type {model.get('type')!r}, expected BPE")
        self.vocab = model["vocab"]
        merges = [tuple(m) if isinstance(m, list) else tuple(m.split(" ")) for m in model["merges"]]
        self.ranks = {pair: rank for rank, pair in enumerate(merges)}
        self.added = {t["content"]: t["id"] for t in spec["added_tokens"]}
        # Longest first, so that at the leftmost match position the longest token wins.
        contents = sorted(self.added, key=len, reverse=True)
        self.added_re = regex.compile("|".join(regex.escape(c) for c in contents)) if contents else None
        self.split_re = regex.compile(oniguruma_pattern(self._split_pattern(spec, tokenizer_json_path)))
        self.bytes_to_chars = byte_alphabet()
        self.cache = {}

    @staticmethod
    def _split_pattern(spec, path):
        pre = spec["pre_tokenizer"]
        steps = pre["pretokenizers"] if pre.get("type") == "Sequence" else [pre]
        for step in steps:
            if step.get("type") == "Split":
                if step.get("behavior") != "Isolated" or step.get("invert"):
                    raise ValueError(f"{path}: only an Isolated, non-inverted Split is supported")
                return step["pattern"]["Regex"]
        raise ValueError(f"{path}: pre_tokenizer has no Split step")

    def bpe(self, word):
        """word: byte-level string -> list of vocabulary strings."""
        if word in self.cache:
            return self.cache[word]
        parts = list(word)
        while len(parts) > 1:
            best, best_rank = None, None
            for i in range(len(parts) - 1):
                rank = self.ranks.get((parts[i], parts[i + 1]))
                if rank is not None and (best_rank is None or rank < best_rank):
                    best, best_rank = i, rank
            if best is None:
                break
            target = (parts[best], parts[best + 1])
            merged, i = [], 0
            while i < len(parts):  # merge every occurrence of the winning pair, left to right
                if i + 1 < len(parts) and (parts[i], parts[i + 1]) == target:
                    merged.append(target[0] + target[1])
                    i += 2
                else:
                    merged.append(parts[i])
                    i += 1
            parts = merged
        self.cache[word] = parts
        return parts

    def encode_plain(self, text):
        ids = []
        for piece in self.split_re.findall(unicodedata.normalize("NFC", text)):
            word = "".join(self.bytes_to_chars[b] for b in piece.encode("utf-8"))
            for token in self.bpe(word):
                if token not in self.vocab:
                    raise ValueError(f"BPE produced {token!r}, which is not in the vocabulary")
                ids.append(self.vocab[token])
        return ids

    def encode(self, text):
        ids, cursor = [], 0
        if self.added_re is not None:
            for m in self.added_re.finditer(text):
                if m.start() > cursor:
                    ids += self.encode_plain(text[cursor:m.start()])
                ids.append(self.added[m.group(0)])
                cursor = m.end()
        if cursor < len(text):
            ids += self.encode_plain(text[cursor:])
        return ids


def load(directory):
    return QwenTokenizer(os.path.join(directory, "tokenizer.json"))


def check_cases(directory):
    tok = load(directory)
    failures = 0
    with open(os.path.join(directory, "cases.jsonl"), encoding="utf-8") as f:
        cases = [json.loads(line) for line in f if line.strip()]
    for case in cases:
        got = tok.encode(case["text"])
        if got != case["ids"]:
            failures += 1
            print(f"FAIL {case['what']}: got {got[:20]} expected {case['ids'][:20]}", file=sys.stderr)
    print(f"tokenizer reference: {len(cases) - failures}/{len(cases)} cases equal")
    return failures == 0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("directory")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--text")
    group.add_argument("--check", action="store_true")
    args = parser.parse_args()
    if args.check:
        sys.exit(0 if check_cases(args.directory) else 1)
    print(",".join(str(i) for i in load(args.directory).encode(args.text)))


if __name__ == "__main__":
    main()
