"""The teleoperation page: Meshcat's own page with the session's overlay, served beside Meshcat.

Drake's Meshcat serves its page (``meshcat.html``) and talks to it over a websocket; it has no
way to add a script to that page. The session serves the page itself (:class:`PageServer`, a
small HTTP server on the next free port after Meshcat's): Drake's ``meshcat.html`` as installed
with pydrake, pointed at Meshcat's websocket, with ``teleop.js`` and ``teleop.css`` (beside
this module) added. They draw, over the scene:

- a status line at the top that says what to do next (press Enter to start, move toward the
  green ghost, close the gripper, stitching, the verdict with its reason at the end), fixed to
  the window so that it is visible whatever its size, and a second line with the guidance, the
  speed, the simulated time and the real-time rate;
- a legend of the scene's colours;
- the gamepad's rumble (the Gamepad API's ``vibrationActuator.playEffect("dual-rumble")``)
  scaled to the rendered guidance force over its limit, on whenever a gamepad is connected
  (a check box turns it off);

and they keep Space, the arrows and Page Up/Down from scrolling the page (the keys are the
person's, not the browser's).

The page's state (the status, the force, the simulated time) reaches it as server-sent events
(``GET /state``, one JSON object per event): :meth:`PageServer.publish` sets it, and every open
page receives the newest one. The last state (the verdict) is delivered before the session
ends (:meth:`PageServer.wait_delivered`) and stays on the page after it.
"""

from __future__ import annotations

import json
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

_HERE = Path(__file__).resolve().parent
#: Meshcat's page computes its websocket address from its own; the served page asks Meshcat's port.
_WS_LINE = "url = location.toString();"
_TYPES = {".js": "text/javascript", ".css": "text/css", ".html": "text/html", ".ico": "image/x-icon"}


def meshcat_page(meshcat_port: int) -> str:
    """Drake's ``meshcat.html`` with the websocket on Meshcat's port (of the page's host) and the
    teleop overlay's stylesheet and script added."""
    from pydrake.common import FindResourceOrThrow

    html = Path(FindResourceOrThrow("drake/geometry/meshcat.html")).read_text(encoding="utf-8")
    if html.count(_WS_LINE) != 1 or html.count("</body>") != 1:
        raise RuntimeError("pydrake's meshcat.html does not have the websocket line "
                           f"{_WS_LINE!r} the teleop page points at Meshcat's port: this pydrake is not supported")
    html = html.replace(_WS_LINE, f'url = "http://" + location.hostname + ":{int(meshcat_port)}/";')
    return html.replace("</body>", '<link rel="stylesheet" href="teleop.css">\n'
                                   '<script type="text/javascript" src="teleop.js"></script>\n</body>')


def check_host(host: str) -> str:
    """``--host``: an address of this machine the page can listen on (a ValueError saying why not)."""
    if host in ("*", ""):
        return host
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as err:
        raise ValueError(f"--host {host!r}: not an address or host name of this network "
                         f"({getattr(err, 'strerror', None) or err}); give e.g. localhost, 0.0.0.0 or this machine's address") from None
    for family, kind, proto, _, address in infos:
        if family != socket.AF_INET:  # the page's server (http.server) listens on IPv4 only
            continue
        with socket.socket(family, kind, proto) as probe:
            try:
                probe.bind((address[0], 0))
                return host
            except OSError:
                continue
    raise ValueError(f"--host {host!r}: not an IPv4 address of this machine (nothing can listen there); "
                     "give e.g. localhost, 0.0.0.0 or one of this machine's IPv4 addresses")


def listen_address(host: str) -> str:
    """What a server binds for ``--host`` (``*`` and the empty string: every interface)."""
    return "" if host in ("*", "") else host


def url_host(host: str) -> str:
    """The host name a page's URL shows for ``--host`` (this machine's name when every interface listens)."""
    return socket.gethostname() if host in ("*", "", "0.0.0.0", "::") else host


class PageServer:
    """Serves the teleop page (``/``), Meshcat's script (``/meshcat.js``), the overlay
    (``/teleop.js``, ``/teleop.css``) and the page's state (``/state``, server-sent events) on
    ``host`` at the first free port of ``ports`` (a sequence)."""

    def __init__(self, meshcat_port: int, host: str = "localhost", ports=range(7001, 7100)):
        from pydrake.common import FindResourceOrThrow

        files = {"/": meshcat_page(meshcat_port).encode("utf-8")}
        for name in ("meshcat.js", "meshcat.ico"):
            files["/" + name] = Path(FindResourceOrThrow(f"drake/geometry/{name}")).read_bytes()
        for name in ("teleop.js", "teleop.css"):
            files["/" + name] = (_HERE / name).read_bytes()
        files["/index.html"] = files["/meshcat.html"] = files["/"]
        files["/favicon.ico"] = files["/meshcat.ico"]
        self._files = files
        self._cond = threading.Condition()
        self._state, self._version, self._closing = {}, 0, False
        self._delivered = {}  # client id → the version last written to it
        self._host = host
        self._httpd = None
        last_error = None
        for port in ports:
            try:
                self._httpd = ThreadingHTTPServer((listen_address(host), port), self._handler())
                break
            except OSError as err:  # taken: the next one
                last_error = err
        if self._httpd is None:
            raise RuntimeError(f"no free port for the teleop page among {len(ports)} on {host!r}"
                               + (f" ({last_error.strerror})" if last_error else ""))
        self._httpd.daemon_threads = True
        self.port = self._httpd.server_address[1]
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="teleop-page", daemon=True)
        self._thread.start()

    def url(self) -> str:
        return f"http://{url_host(self._host)}:{self.port}/"

    def publish(self, state: dict) -> None:
        """The page's new state (a JSON-able dict); every open page receives it."""
        with self._cond:
            self._state = dict(state)
            self._version += 1
            self._cond.notify_all()

    def wait_delivered(self, timeout: float) -> bool:
        """Waits until every open page has received the newest state (at most ``timeout`` s)."""
        with self._cond:
            return self._cond.wait_for(lambda: all(v == self._version for v in self._delivered.values()), timeout)

    def pages(self) -> int:
        """How many pages are receiving the state."""
        with self._cond:
            return len(self._delivered)

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._httpd.shutdown()
        self._httpd.server_close()

    def _handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # (no access log on the session's terminal)
                pass

            def do_GET(self):
                path = self.path.split("?", 1)[0]
                if path == "/state":
                    return self._events()
                body = server._files.get(path)
                if body is None:
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", _TYPES.get(Path(path).suffix, "text/html") + "; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def _events(self):
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                me, seen = object(), -1
                cond = server._cond
                try:
                    with cond:
                        server._delivered[me] = seen
                    while True:
                        with cond:
                            cond.wait_for(lambda: server._version != seen or server._closing, timeout=5.0)
                            if server._closing:
                                return
                            version, state = server._version, server._state
                        if version != seen:
                            self.wfile.write(b"data: " + json.dumps(state).encode("utf-8") + b"\n\n")
                        else:
                            self.wfile.write(b": idle\n\n")  # (finds a page gone)
                        self.wfile.flush()
                        seen = version
                        with cond:
                            server._delivered[me] = seen
                            cond.notify_all()
                except OSError:  # the page went away
                    pass
                finally:
                    with cond:
                        server._delivered.pop(me, None)
                        cond.notify_all()

        return Handler


__all__ = ["PageServer", "check_host", "listen_address", "meshcat_page", "url_host"]
