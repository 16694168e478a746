"""PoseGen's application layer: the `posegen` command line, above the numpy core
(posegen_core), the file formats (exporters) and training (train)."""
