"""Stage 2: the head model (head files, limits, safety settings), transports, cameras, poses, and
opening a head with its transport and camera (``rig``).  Knows nothing of datasets or features."""
