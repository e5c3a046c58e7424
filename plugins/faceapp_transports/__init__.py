"""Built-in transports: ``null`` (dry run), ``frame`` (configurable RS485 byte frames) and
``maestro`` (Pololu Maestro servo controllers)."""
from __future__ import annotations

import faceapp
from faceapp.hardware.transport import NullTransport, TransportKind

from .frame import FRAME_KIND
from .maestro import MAESTRO_KIND


def _open_null(head, port=None, **options):
    return NullTransport(head, rate_hz=options.get("rate_hz"), clock=options.get("clock"))


@faceapp.hookimpl
def faceapp_transports():
    return [TransportKind("null", "sends nothing and keeps the last values (dry runs)", _open_null,
                          needs_port=False),
            FRAME_KIND, MAESTRO_KIND]
