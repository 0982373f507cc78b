"""Pure, vectorised transforms shared by ingest, export and the trainer."""
