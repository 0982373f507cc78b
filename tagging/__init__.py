"""Scene and activity tags from an episode's free text (ARCHITECTURE.md §1: ground, above `core`).

Its own package because two stages use it and stages never import each other: ingest tags every
episode with the shipped lexicon (`tag_episode`), curation re-tags with a user's lexicon and the
semantic classifier (`tag_texts`, fed by `curation.embed`).

- `tagging.lexicon`: `lexicon.toml` (shipped, extensible) read through `core.settings`, checked, compiled
- `tagging.tagger`: the lexicon pass, implications, the semantic fallback, the catalog fields
"""

from tagging.lexicon import SEMANTIC_MODEL, SHIPPED_LEXICON, Lexicon, LexiconError, Tag, load_lexicon, shipped_lexicon
from tagging.tagger import EpisodeText, TagResult, TextEmbedder, match_words, tag_episode, tag_texts, tagger_name

__all__ = [
    "SEMANTIC_MODEL",
    "SHIPPED_LEXICON",
    "EpisodeText",
    "Lexicon",
    "LexiconError",
    "Tag",
    "TagResult",
    "TextEmbedder",
    "load_lexicon",
    "match_words",
    "shipped_lexicon",
    "tag_episode",
    "tag_texts",
    "tagger_name",
]
