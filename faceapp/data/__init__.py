"""Stage 3: data on disk: datasets, the recording protocol and recorder, observations and feature files
(OpenFace 2.x columns)."""
