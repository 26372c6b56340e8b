"""meshcat's server (zmq in, HTTP/websocket out to the browser) bound to 127.0.0.1 only.

meshcat 0.3.2's ``ZMQWebSocketBridge`` passes its ``host`` to the zmq URL only and starts the HTTP/websocket
server with ``app.listen(port)``, which binds every interface (0.0.0.0 and [::]): ``meshcat.Visualizer()`` would
expose the viewer, and the scene, to the network. This bridge listens on 127.0.0.1 for both.
:func:`cemsim.viz.scene.live_view` starts it as ``python -m cemsim.viz.meshcat_server``; like meshcat's own
server it prints ``zmq_url=...`` and ``web_url=...`` and serves until it is terminated.
"""

from __future__ import annotations

import subprocess
import sys

__all__ = ["LOOPBACK", "start_server"]

LOOPBACK = "127.0.0.1"


def _bridge_class():
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        """meshcat's bridge with the tornado application listening on 127.0.0.1."""

        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kwargs: listen(port, address=LOOPBACK, **kwargs)
            return app

    return LoopbackBridge


def start_server(timeout_s=30.0):
    """Start the loopback bridge as a subprocess; returns ``(process, zmq_url, web_url)``.

    Raises
    ------
    cemsim.errors.CemsimError
        When the server does not report its addresses within ``timeout_s`` (s).
    """
    import threading

    from cemsim.errors import CemsimError

    proc = subprocess.Popen([sys.executable, "-u", "-m", "cemsim.viz.meshcat_server"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, start_new_session=True, text=True)
    urls = {}

    def read():
        for line in proc.stdout:
            key, _, value = line.strip().partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
            if len(urls) == 2:
                return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout_s)
    if len(urls) != 2:
        proc.kill()
        proc.wait()
        raise CemsimError(f"the meshcat server did not start within {timeout_s:g} s")
    return proc, urls["zmq_url"], urls["web_url"]


def main():
    bridge = _bridge_class()(host=LOOPBACK)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":  # pragma: no cover - run as a subprocess
    main()
