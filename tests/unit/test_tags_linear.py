"""Issue 25 item 17: `tagging.match_words` is linear in the text and gives the quadratic rule's tags."""

import random
import time

from tagging import match_words, shipped_lexicon
from tagging.tagger import field_text


def reference(lexicon, kind: str, text: str) -> dict[str, list[str]]:
    """The rule as first written (every match against every other): a match loses to an overlapping,
    strictly longer match of another tag."""
    found = []
    for tag in lexicon.of_kind(kind):
        if tag.pattern is not None:
            found += [(m.start(), m.end(), tag.name, m.group(0)) for m in tag.pattern.finditer(text)]
    out: dict[str, list[str]] = {}
    for start, end, name, words in found:
        beaten = any(other != name and e - s > end - start and s < end and start < e for s, e, other, _ in found)
        if not beaten and words not in out.setdefault(name, []):
            out[name].append(words)
    return {k: v for k, v in out.items() if v}


def test_the_linear_matcher_gives_the_reference_tags_on_texts_of_lexicon_words():
    lexicon = shipped_lexicon()
    words = sorted({w for tag in lexicon.tags.values() for w in tag.words} | {"the", "in", "a", "then"})
    rng = random.Random(0)
    for _ in range(300):
        text = field_text(lexicon, " ".join(rng.choice(words) for _ in range(rng.randint(1, 40))))
        for kind in ("scene", "activity"):
            assert match_words(lexicon, kind, text) == reference(lexicon, kind, text), text


def test_a_megabyte_of_text_is_matched_in_seconds():
    lexicon = shipped_lexicon()
    text = field_text(lexicon, ("fold the shirt in the coffee shop kitchen " * 25_000)[:1_000_000])
    began = time.perf_counter()
    found = match_words(lexicon, "scene", text)
    assert time.perf_counter() - began < 10  # the quadratic rule: 400 KB took 34 s, 1 MB over 120 s
    assert found == {"laundry": ["shirt"], "restaurant": ["coffee shop"], "kitchen": ["kitchen"]}
