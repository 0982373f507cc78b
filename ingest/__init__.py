"""One converter per source. Each turns one native episode into workspace rows and media."""
