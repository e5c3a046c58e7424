"""Mirror pages for the GUI tests, made the way an operator opens one; conftest's
``_shut_mirror_pages`` shuts down every page in :data:`PAGES` after each test."""
from __future__ import annotations

from faceapp.gui.mirror_page import MirrorPage
from faceapp.plugins import registries

PAGES: list[MirrorPage] = []


def open_page(qtbot, model=None, source: str = "sim-person", size: tuple[int, int] = (1200, 700),
              **values) -> MirrorPage:
    """A shown Mirror page with ``model`` and ``source`` filled in and the form's ``values`` set."""
    page = MirrorPage(registries())
    qtbot.addWidget(page)
    PAGES.append(page)
    page.resize(*size)
    page.show()
    if model is not None:
        page.form.set_model(str(model))
    page.form.set_source(source)
    page.form.set_values(values)
    return page
