"""Stage 6: live work on a head: the Qt-free pose session, pose-stream playback (and the mirror loop,
smoothing, alignment and expressions as they come)."""
