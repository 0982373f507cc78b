"""Scene and activity tags from an episode's free text, with the reason each tag was given.

No source records indoor/outdoor or household/retail (reference/ego_formats.md §1.5, §4.3), so tags
come from text: the scene/environment text, the task instruction and the subtask texts. First the
lexicon (`tagging/lexicon.toml`, extensible; see `tagging.lexicon`): words and phrases per tag,
implications (a kitchen is in a home, indoors) blocked by what the text itself names (a restaurant
kitchen is no home). Text the lexicon cannot place goes to a semantic classifier: the sentence
embedding of the text against each tag's description and examples (all-MiniLM-L6-v2, see
`curation.embed`), accepted only above a similarity floor and, for scenes, by a margin over the best
tag of another kind of place.

Scene tags come from the scene text, else from the task and subtask texts (a task mentioning a
shopping bag does not move a home kitchen into a shop); activity tags from the task and subtask
texts, else from the scene text. Every tag carries a reason: the matched words and the field they
were in, "implied by <tag>", or the similarity the classifier found.
"""

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tagging.lexicon import KINDS, SEMANTIC_MODEL, Lexicon, normalize_words, shipped_lexicon

# Tagging reads at most this much of each text (scene, task, subtasks): a sentence names its place and
# activity early; a megabyte of task text (hostile, or a log pasted by mistake) must not stall ingest.
TAG_TEXT_CHARS = 4096


class TextEmbedder(Protocol):
    """What the semantic classifier needs of `curation.embed.Embedder`: texts → unit vectors [N, D]."""

    def embed(self, texts: list[str]) -> NDArray[np.float32]: ...


@dataclass(frozen=True)
class EpisodeText:
    scene_text: str = ""
    task: str = ""
    subtasks: tuple[str, ...] = ()

    @classmethod
    def of(cls, scene_text: str | None, task: str | None, subtasks: Iterable[Any] | None) -> "EpisodeText":
        """From catalog fields; `subtasks` are the catalog's {"text", ...} records or plain strings."""
        texts = [(s.get("text") if isinstance(s, dict) else s) or "" for s in (subtasks or [])]
        unique = tuple(dict.fromkeys(t[:TAG_TEXT_CHARS].strip() for t in texts if t and t.strip()))
        return cls((scene_text or "")[:TAG_TEXT_CHARS].strip(), (task or "")[:TAG_TEXT_CHARS].strip(), unique)

    def task_texts(self) -> list[str]:
        return [t for t in (self.task, *self.subtasks) if t]


@dataclass
class TagResult:
    scene_tags: list[str]
    activity_tags: list[str]
    reasons: list[dict[str, str]]  # {"tag", "reason"}, one per tag (the catalog's tag_reasons records)
    semantic_pending: bool = False  # the lexicon left text unplaced and no classifier was run

    def catalog_fields(self, tagger: str) -> dict[str, Any]:
        """The catalog columns of these tags (schemas.EPISODE: scene_tags ... tagger)."""
        return {
            "scene_tags": self.scene_tags,
            "activity_tags": self.activity_tags,
            "tag_reasons": self.reasons,
            "tagger": tagger,
        }


def field_text(lexicon: Lexicon, text: str) -> str:
    """A field's text as the lexicon matches it: "label:" prefixes named by the lexicon dropped, words normalized."""
    lowered = text.lower()
    if lexicon.label_pattern is not None:
        lowered = lexicon.label_pattern.sub(r"\1 ", lowered)
    return normalize_words(lowered)


def match_words(lexicon: Lexicon, kind: str, text: str) -> dict[str, list[str]]:
    """Tag → the words of `text` that matched it; a longer phrase of another tag of the same kind
    that overlaps a shorter match wins ("coffee shop" → restaurant, not retail's "shop").

    Linear in the text: overlaps are found by one sweep over the matches in text order (one tag's
    matches never overlap each other, so a point of the text lies in at most one match per tag)."""
    found: list[tuple[int, int, str, str]] = []  # (start, end, tag, words), tag by tag
    for tag in lexicon.of_kind(kind):
        if tag.pattern is not None:
            found += [(m.start(), m.end(), tag.name, m.group(0)) for m in tag.pattern.finditer(text)]
    beaten = _beaten(found)
    out: dict[str, list[str]] = {}
    for i, (_, _, name, words) in enumerate(found):
        if i not in beaten and words not in out.setdefault(name, []):
            out[name].append(words)
    return {k: v for k, v in out.items() if v}


def _beaten(found: list[tuple[int, int, str, str]]) -> set[int]:
    """Indices of the matches overlapped by a strictly longer match of another tag."""
    beaten: set[int] = set()
    active: list[int] = []  # matches still open at the sweep's position
    for i in sorted(range(len(found)), key=lambda k: found[k][0]):
        start, end, name, _ = found[i]
        active = [j for j in active if found[j][1] > start]
        for j in active:  # each starts at or before `start` and ends after it: they overlap
            s, e, other, _ = found[j]
            if other != name:
                if e - s > end - start:
                    beaten.add(i)
                elif end - start > e - s:
                    beaten.add(j)
        active.append(i)
    return beaten


def _lexicon_tags(lexicon: Lexicon, kind: str, fields: dict[str, str]) -> dict[str, str]:
    """Tag → reason, from the words of each field (first field that names a tag gives its reason)."""
    reasons: dict[str, str] = {}
    for field_name, text in fields.items():
        for tag, words in match_words(lexicon, kind, text).items():
            reasons.setdefault(tag, f"lexicon: {', '.join(repr(w) for w in words)} in {field_name}")
    return reasons


def _implied(lexicon: Lexicon, direct: dict[str, str]) -> dict[str, str]:
    """Direct tags plus what they imply, except implied tags that conflict with a direct one."""
    given = dict(direct)
    frontier = list(direct)
    while frontier:
        source = frontier.pop(0)
        for tag in lexicon.tags[source].implies:
            if tag in given or any(c in direct for c in lexicon.tags[tag].conflicts):
                continue
            given[tag] = f"implied by {source}"
            frontier.append(tag)
    return given


def _places(lexicon: Lexicon, tags: Iterable[str]) -> bool:
    return any(lexicon.tags[t].places for t in tags)


@dataclass
class _Pending:
    scene: dict[str, str]
    activity: dict[str, str]
    scene_query: str | None  # text for the semantic classifier, where the lexicon could not place it
    activity_query: str | None


def _sentences(texts: Iterable[str]) -> str:
    return ". ".join(t.rstrip(" .") for t in texts if t.rstrip(" ."))


def _lexicon_pass(lexicon: Lexicon, text: EpisodeText) -> _Pending:
    scene_fields = {"scene_text": field_text(lexicon, text.scene_text)}
    task_fields = {
        "task": field_text(lexicon, text.task),
        # " | " keeps a phrase from spanning two subtasks
        "subtasks": " | ".join(field_text(lexicon, s) for s in text.subtasks),
    }
    scene = _lexicon_tags(lexicon, "scene", scene_fields)
    if not _places(lexicon, scene):
        scene.update({k: v for k, v in _lexicon_tags(lexicon, "scene", task_fields).items() if k not in scene})
    activity = _lexicon_tags(lexicon, "activity", task_fields if text.task_texts() else scene_fields)
    everything = _sentences([text.scene_text, *text.task_texts()])
    activity_text = _sentences(text.task_texts()) or text.scene_text
    return _Pending(
        scene=scene,
        activity=activity,
        scene_query=everything if everything and not _places(lexicon, scene) else None,
        activity_query=activity_text if activity_text and not activity else None,
    )


def _short(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


class _Classifier:
    """Nearest tag description, per kind, over sentence embeddings."""

    def __init__(self, lexicon: Lexicon, embedder: TextEmbedder) -> None:
        self.lexicon, self.embedder = lexicon, embedder
        self.tags = {k: [t for t in lexicon.of_kind(k) if t.semantic] for k in KINDS}
        phrases = [p for k in KINDS for t in self.tags[k] for p in t.phrases]
        vectors = embedder.embed(phrases)
        self.phrase_vectors: dict[str, NDArray[np.float32]] = {}
        i = 0
        for k in KINDS:
            for t in self.tags[k]:
                self.phrase_vectors[t.name] = vectors[i : i + len(t.phrases)]
                i += len(t.phrases)

    def scores(self, kind: str, vectors: NDArray[np.float32]) -> NDArray[np.float32]:
        """[texts, tags of kind] best similarity over each tag's phrases."""
        return np.stack([(vectors @ self.phrase_vectors[t.name].T).max(axis=1) for t in self.tags[kind]], axis=1)

    def _related(self, a: str, b: str) -> bool:
        return a in self.lexicon.tags[b].implies or b in self.lexicon.tags[a].implies

    def choose(self, kind: str, text: str, scores: NDArray[np.float32]) -> tuple[str, str] | None:
        names = [t.name for t in self.tags[kind]]
        order = np.argsort(-scores, kind="stable")
        best = names[order[0]]
        floor = self.lexicon.semantic_min_similarity if kind == "scene" else self.lexicon.activity_min_similarity
        if kind == "scene":
            venue = self.lexicon.venue_of(best)
            rivals = [j for j in order[1:] if self.lexicon.venue_of(names[j]) != venue]
        else:
            # cleaning ⊂ manipulation: a tag and what it implies (or is implied by) are no rivals
            rivals = [j for j in order[1:] if not self._related(best, names[j])]
        runner = rivals[0] if rivals else None
        score = float(scores[order[0]])
        margin = score - float(scores[runner]) if runner is not None else 1.0
        if score < floor or margin < self.lexicon.semantic_min_margin:
            return None
        versus = f"; next {names[runner]} {scores[runner]:.2f}" if runner is not None else ""
        return best, f"semantic: {score:.2f} to the {best} description for {_short(text)!r}{versus}"


def tag_texts(texts: Sequence[EpisodeText], lexicon: Lexicon, embedder: TextEmbedder | None = None) -> list[TagResult]:
    """Tags of many episodes; the unplaced texts of all of them go to the classifier in one batch.

    `embedder=None` skips the classifier: lexicon tags only, `semantic_pending` where it was needed.
    """
    pending = [_lexicon_pass(lexicon, t) for t in texts]
    queries = sorted({q for p in pending for q in (p.scene_query, p.activity_query) if q})
    if queries and embedder is not None:
        classifier = _Classifier(lexicon, embedder)
        vectors = dict(zip(queries, embedder.embed(queries)))
        for p in pending:
            for kind, query, into in (("scene", p.scene_query, p.scene), ("activity", p.activity_query, p.activity)):
                if query:
                    chosen = classifier.choose(kind, query, classifier.scores(kind, vectors[query][None, :])[0])
                    if chosen:
                        into[chosen[0]] = chosen[1]
    results = []
    for p in pending:
        scene, activity = _implied(lexicon, p.scene), _implied(lexicon, p.activity)
        results.append(
            TagResult(
                scene_tags=sorted(scene),
                activity_tags=sorted(activity),
                reasons=[{"tag": t, "reason": r} for t, r in sorted({**scene, **activity}.items())],
                semantic_pending=embedder is None and bool(p.scene_query or p.activity_query),
            )
        )
    return results


def tagger_name(lexicon: Lexicon, complete: bool = True) -> str:
    """What the catalog's `tagger` records; `curate` re-tags rows whose tagger differs from its own
    (another lexicon, or text still waiting for the semantic classifier)."""
    return f"lexicon:{lexicon.signature}+{SEMANTIC_MODEL if complete else 'semantic-pending'}"


def tag_episode(scene_text: str | None, task: str | None, subtasks: Iterable[Any] | None) -> dict[str, Any]:
    """Catalog fields (scene_tags, activity_tags, tag_reasons, tagger) of one episode at ingest.

    Ingest tags with the shipped lexicon only. Text the lexicon cannot place is marked pending in
    `tagger`, and the next `curate` classifies the pending texts of all episodes in one batch: loading
    the sentence model in every ingest worker (~10 s and ~0.5 GB each) for a few strings would cost
    more than the whole classification, and the tags come out the same either way.
    """
    lexicon = shipped_lexicon()
    result = tag_texts([EpisodeText.of(scene_text, task, subtasks)], lexicon, None)[0]
    return result.catalog_fields(tagger_name(lexicon, complete=not result.semantic_pending))
