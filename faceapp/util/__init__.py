"""Stage 1, below everything: clock, files, paths, progress, settings, errors, parameter declarations,
the newest-value hand-over.  Imports nothing else of faceapp."""
