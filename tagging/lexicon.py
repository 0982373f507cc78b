"""The tag lexicon: `tagging/lexicon.toml` (shipped) with user files merged over it, checked and compiled.

A tag has words and phrases (matched as whole words with their plural and verb forms), tags it
implies, tags that block an implication, a group (setting, venue, room; activity), and a description
and examples for the semantic classifier. The form is documented at the head of `lexicon.toml`.
"""

import functools
import hashlib
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.errors import ActivescaleError
from core.settings import read_toml

SHIPPED_LEXICON = Path(__file__).with_name("lexicon.toml")
SEMANTIC_MODEL = "all-MiniLM-L6-v2"  # the sentence model `curation.embed` loads for the classifier
KINDS = ("scene", "activity")
GROUPS = {"scene": ("setting", "venue", "room"), "activity": ("activity",)}
TAG_KEYS = {"kind", "group", "words", "implies", "conflicts", "places", "semantic", "description", "examples"}
LIST_KEYS = ("words", "implies", "conflicts", "examples")
SETTINGS: dict[str, Any] = {
    "ignore_labels": [],
    "semantic_min_similarity": 0.33,
    "semantic_min_margin": 0.04,
    "activity_min_similarity": 0.35,
}


class LexiconError(ActivescaleError, ValueError):
    """A lexicon file that is unreadable or breaks the lexicon's form."""


@dataclass(frozen=True)
class Tag:
    """One `[tag.<name>]` table of the lexicon, checked, with its words compiled."""

    name: str  # the tag as the catalog's scene_tags/activity_tags hold it
    kind: str  # "scene" (where) or "activity" (what was done)
    group: str  # scene: setting | venue | room; activity: activity
    words: tuple[str, ...]  # phrases matched as whole words (with plural and verb forms)
    implies: tuple[str, ...]  # tags given along with this one ...
    conflicts: tuple[str, ...]  # ... unless the text names one of these
    places: bool  # the tag says where the episode was (else scene text falls back to the task texts)
    semantic: bool  # the semantic classifier may give it
    description: str  # the sentence the classifier compares unplaced text with
    examples: tuple[str, ...]  # more phrases the classifier compares with (best match wins)
    pattern: re.Pattern[str] | None  # `words` as one regex (None: no words)

    @property
    def phrases(self) -> tuple[str, ...]:
        """What the semantic classifier compares text with."""
        return (self.description, *self.examples)


@dataclass(frozen=True)
class Lexicon:
    tags: dict[str, Tag]
    ignore_labels: tuple[str, ...]
    semantic_min_similarity: float
    semantic_min_margin: float
    activity_min_similarity: float
    signature: str  # of the merged lexicon: stored in the catalog's `tagger`, re-tag when it changes
    label_pattern: re.Pattern[str] | None = field(default=None, compare=False)

    def of_kind(self, kind: str) -> list[Tag]:
        return [t for t in self.tags.values() if t.kind == kind]

    def venue_of(self, tag: str) -> str:
        """The kind of place a scene tag stands for: a venue itself, a room the venue it implies."""
        t = self.tags[tag]
        if t.group == "room":
            return next((i for i in t.implies if self.tags[i].group == "venue"), tag)
        return tag


# -- loading ----------------------------------------------------------------------------------------


def _merge(base: dict[str, Any], extra: dict[str, Any], label: str) -> dict[str, Any]:
    out = {"settings": dict(base.get("settings", {})), "tag": {k: dict(v) for k, v in base.get("tag", {}).items()}}
    unknown = set(extra) - {"settings", "tag"}
    if unknown:
        raise LexiconError(f"{label}: unknown top-level keys {sorted(unknown)} (expected [settings] and [tag.<name>])")
    out["settings"].update(extra.get("settings", {}))
    for name, entry in extra.get("tag", {}).items():
        if not isinstance(entry, dict):
            raise LexiconError(f"{label}: tag.{name} must be a table")
        merged = out["tag"].setdefault(name, {})
        for key, value in entry.items():
            if key in LIST_KEYS and key in merged:
                merged[key] = [*merged[key], *(v for v in value if v not in merged[key])]
            else:
                merged[key] = value
    return out


def normalize_words(text: str) -> str:
    """Lower case, "_", "-" and "/" as spaces, punctuation dropped, single spaces: what words match in."""
    text = re.sub(r"[_\-/]+", " ", text.lower())
    text = re.sub(r"[^\w\s']+", " ", text)
    return re.sub(r"\s+", " ", text).strip()


def _inflected(word: str) -> str:
    """A regex for a word and its plural/verb forms (fold: folds, folded, folding; tidy: tidies)."""
    if len(word) <= 2 or not word.isalpha():
        return re.escape(word)
    if word.endswith("e"):
        return re.escape(word[:-1]) + "(?:e|es|ed|ing)"
    if word.endswith("y") and word[-2] not in "aeiou":
        return re.escape(word[:-1]) + "(?:y|ies|ied|ying)"
    last = re.escape(word[-1])
    return re.escape(word) + f"(?:s|es|ed|ing|{last}ed|{last}ing)?"


def _pattern(words: Sequence[str]) -> re.Pattern[str] | None:
    phrases = sorted({normalize_words(w) for w in words if normalize_words(w)}, key=len, reverse=True)
    if not phrases:
        return None
    alternatives = [" ".join(_inflected(token) for token in phrase.split(" ")) for phrase in phrases]
    return re.compile(r"(?<!\w)(?:" + "|".join(alternatives) + r")(?!\w)")


def _tag(name: str, entry: dict[str, Any], label: str) -> Tag:
    """One `[tag.<name>]` table checked (the tags it names are checked once all are read)."""
    where = f"{label}: tag.{name}"
    unknown = set(entry) - TAG_KEYS
    if unknown:
        raise LexiconError(f"{where}: unknown keys {sorted(unknown)} (known: {sorted(TAG_KEYS)})")
    kind = entry.get("kind")
    if kind not in KINDS:
        raise LexiconError(f"{where}: kind must be one of {KINDS}, got {kind!r}")
    group = entry.get("group", GROUPS[kind][0] if kind == "activity" else None)
    if group not in GROUPS[kind]:
        raise LexiconError(f"{where}: group of a {kind} tag must be one of {GROUPS[kind]}, got {group!r}")
    for key in LIST_KEYS:
        value = entry.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise LexiconError(f"{where}: {key} must be a list of strings")
    semantic = bool(entry.get("semantic", True))
    description = str(entry.get("description", "")).strip()
    if semantic and not description:
        raise LexiconError(f"{where}: a description is needed for the semantic classifier (or semantic = false)")
    return Tag(
        name=name,
        kind=kind,
        group=group,
        words=tuple(entry.get("words", [])),
        implies=tuple(entry.get("implies", [])),
        conflicts=tuple(entry.get("conflicts", [])),
        places=bool(entry.get("places", group in ("venue", "room"))),
        semantic=semantic,
        description=description,
        examples=tuple(entry.get("examples", [])),
        pattern=_pattern(entry.get("words", [])),
    )


def _build(data: dict[str, Any], label: str) -> Lexicon:
    settings = {**SETTINGS, **data.get("settings", {})}
    unknown = set(settings) - set(SETTINGS)
    if unknown:
        raise LexiconError(f"{label}: unknown [settings] keys {sorted(unknown)} (known: {sorted(SETTINGS)})")
    raw = data.get("tag", {})
    if not raw:
        raise LexiconError(f"{label}: no [tag.<name>] tables")
    tags = {name: _tag(name, entry, label) for name, entry in raw.items()}
    for tag in tags.values():
        for key in ("implies", "conflicts"):
            missing = [t for t in getattr(tag, key) if t not in tags]
            if missing:
                raise LexiconError(f"{label}: tag.{tag.name}.{key} names unknown tags {missing}")
    labels = [normalize_words(lbl).replace(" ", "_") for lbl in settings["ignore_labels"]]
    label_pattern = re.compile(r"(^|[;,|\n])\s*(?:" + "|".join(map(re.escape, labels)) + r")\s*:") if labels else None
    signature = hashlib.sha256(json.dumps(data, sort_keys=True, ensure_ascii=False).encode()).hexdigest()[:12]
    return Lexicon(
        tags=tags,
        ignore_labels=tuple(labels),
        semantic_min_similarity=float(settings["semantic_min_similarity"]),
        semantic_min_margin=float(settings["semantic_min_margin"]),
        activity_min_similarity=float(settings["activity_min_similarity"]),
        signature=signature,
        label_pattern=label_pattern,
    )


def load_lexicon(extra: Sequence[str | Path] = (), *, shipped: bool = True) -> Lexicon:
    """The shipped lexicon with each `extra` file merged over it (or only the extra files)."""
    data: dict[str, Any] = read_toml(SHIPPED_LEXICON, LexiconError, "lexicon") if shipped else {}
    label = str(SHIPPED_LEXICON) if shipped else "lexicon"
    for path in extra:
        data = _merge(data, read_toml(path, LexiconError, "lexicon"), str(path))
        label = str(path)
    return _build(data, label)


@functools.cache
def shipped_lexicon() -> Lexicon:
    return load_lexicon()
