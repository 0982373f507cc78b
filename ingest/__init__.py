"""Ingest: one converter per source, each a package `ingest/<source>/` defining `CONVERTER`
(`ingest.converter.Converter`). Adding a source is one package plus one name below; the command
line, the demo and `activescale settings` loop over this list.
"""

SOURCES = ("amp", "agibot", "robocoin", "egoverse", "egolive", "lerobot", "aria")
