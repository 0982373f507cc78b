"""The ground every stage stands on: shared services, no stage logic (ARCHITECTURE.md §1, layer 2).

- `core.errors`: the root of every error that crosses a package boundary
- `core.storage`: a local folder or any fsspec URI, written atomically
- `core.workspace`: the workspace layout, its catalog API and the ingest journal (batched commits)
- `core.catalog`: the catalog's two Delta Lake tables (`core.legacy_catalog` migrates a parquet one)
- `core.video`: video I/O (encode once, stream copy, probe, media facts)
- `core.settings`: settings files (TOML merged over shipped defaults, typed validation)
"""

__version__ = "0.1.0"
