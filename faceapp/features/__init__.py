"""Stage 4: from frames to features: the extractor interface, feature kinds, the generic face model,
landmark groups, and extraction of datasets and files."""
