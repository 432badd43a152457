"""Where a Foxglove WebSocket server of flexlink listens by default (no rosbags, no numpy).

Apart from :mod:`.stream` (the server), so that the ``flexlink`` parser (``--host`` and
``--port`` of ``flexlink bag serve`` and ``flexlink watch --foxglove``) is built without the
bag readers and the server.
"""

from typing import Final

__all__ = ['DEFAULT_HOST', 'DEFAULT_PORT']

#: Where the server listens by default: loopback only (the protocol has no authentication).
DEFAULT_HOST: Final = '127.0.0.1'
#: The Foxglove WebSocket protocol's usual port.
DEFAULT_PORT: Final = 8765
