"""The operator's Qt window (PySide6 + pyqtgraph): the only place in faceapp that imports Qt.

The pieces are thin views over core objects (napari's model/Qt split): the Qt-free
:mod:`faceapp.live.session` holds the head, the commanded pose and the link to the head, and
:mod:`.session` turns its events into Qt signals; the panels show it and change it; the workers
(:mod:`.link`, :mod:`.camera_worker`) do all I/O off the GUI thread.  ``faceapp gui`` starts
:func:`faceapp.gui.app.run`.
"""
