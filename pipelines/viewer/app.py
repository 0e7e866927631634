"""The viewer's life: check the address, start viser, load the object picked (one at a time),
serve until Ctrl-C, stop cleanly; or write the first object's scene as one HTML file."""

from __future__ import annotations

import errno
import socket
import sys
import threading
import time
from pathlib import Path

from core.atomic import write_text
from core.errors import InputError
from pipelines.viewer.config import ViewerConfig
from pipelines.viewer.scene import ObjectScene
from pipelines.viewer.sources import Source, open_source

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def check_port(host: str, port: int) -> None:
    """InputError when ``host:port`` cannot be listened on (in use, or not an address of this machine)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will: TIME_WAIT is free
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise port_in_use(host, port) from None
            raise InputError(f"cannot listen on {host}:{port} ({exc.strerror})") from None


def port_in_use(host: str, port: int) -> InputError:
    return InputError(f"port {port} on {host} is in use: choose another with --port N")


def host_warning(host: str) -> str | None:
    """The one-line warning of a viewer reachable beyond this machine (None on loopback)."""
    if host in LOOPBACK:
        return None
    return f"warning: listening on {host}: the viewer has no authentication, anyone who can reach it sees these files"


class Viewer:
    """A viser server showing the objects of a :class:`Source`, the picked one loaded on demand."""

    def __init__(self, source: Source, config: ViewerConfig, port: int | None = None):
        import viser

        self.source, self.config = source, config
        wanted = config.port if port is None else port
        self.server = viser.ViserServer(host=config.host, port=wanted, label="3d43d view", verbose=False)
        if wanted and self.server.get_port() != wanted:  # viser moves on to a free port by itself; we do not
            self.server.stop()
            raise port_in_use(config.host, wanted)
        self.server.gui.configure_theme(control_width="large")
        self.scene: ObjectScene | None = None
        self.shown: set[str] = set()
        """Keys of the objects loaded so far (the summary at the end)."""
        self._lock = threading.Lock()
        if len(source.keys) > 1:
            self.picker = self.server.gui.add_dropdown("object", tuple(source.keys), initial_value=source.keys[0])
            self.picker.on_update(lambda _e: self._pick(self.picker.value))
            self.status = self.server.gui.add_markdown(f"{len(source.keys):,d} objects ({source.kind}); "
                                                       "one is loaded at a time")
        try:
            self.show(source.keys[0])
        except BaseException:
            self.server.stop()
            raise

    def _pick(self, key: str) -> None:
        """The panel's object list: a broken object is said there, the viewer goes on."""
        try:
            self.show(key)
            self.status.content = f"{len(self.source.keys):,d} objects ({self.source.kind}); one is loaded at a time"
        except InputError as exc:
            self.status.content = f"**cannot show {key}**: {exc}"

    def show(self, key: str) -> ObjectScene:
        """Load and draw object ``key`` (replacing the one shown)."""
        with self._lock:
            content = self.source.load(key)  # first: an object that cannot be read leaves the one shown
            if self.scene is not None:
                self.scene.remove()
            self.scene = ObjectScene(self.server, content, self.config)
            self.shown.add(key)
            return self.scene

    @property
    def port(self) -> int:
        return self.server.get_port()

    def stop(self) -> None:
        self.server.stop()


def export_html(path: Path, config: ViewerConfig, out: Path) -> Path:
    """Write the scene of the first object of ``path`` as one self-contained HTML file (viser's
    client with the scene embedded; no server, nothing fetched when it is opened)."""
    viewer = Viewer(open_source(path, config), config, port=0)
    try:
        write_text(out, viewer.server.scene.as_html())
    finally:
        viewer.stop()
    return out


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


def serve(path: Path, config: ViewerConfig) -> int:
    """Serve ``path`` until Ctrl-C (or SIGTERM); returns the exit status."""
    import signal

    import logging

    logging.getLogger("websockets").setLevel(logging.WARNING)  # not a line per browser tab
    source = open_source(path, config)
    check_port(config.host, config.port)
    warning = host_warning(config.host)
    if warning:
        print(warning, file=sys.stderr)
    viewer = Viewer(source, config)
    # Ctrl-C and a kill end it the same way, whatever the parent left (a shell's background job
    # starts with SIGINT ignored, and Python then installs no KeyboardInterrupt of its own)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    shown = "localhost" if config.host in LOOPBACK else config.host
    print(f"3d43d view: {source.kind} {path} ({len(source.keys):,d} object{'s' * (len(source.keys) != 1)}) "
          f"at http://{shown}:{viewer.port}/  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    print(f"3d43d view: stopped ({len(viewer.shown):,d} of {len(source.keys):,d} objects looked at)", flush=True)
    return 0
