"""The app's local server: a Bokeh server on one port, one :class:`~tuner.app.page.Page`
per browser session.

It binds to ``127.0.0.1`` by default, on a free port unless one is given, and accepts
websocket connections only from the address it serves (and ``localhost`` on that
port). It reads the page's start (:func:`tuner.app.sources.load_start`) once, before
it binds, so that a bad CONFIG or plant file is one line and no server.
"""

import signal

__all__ = ["serve"]


def serve(config=None, plant=None, h=None, *, host="127.0.0.1", port=0, ready=None):
    """Serve the app until interrupted (Ctrl-C or SIGTERM).

    Parameters
    ----------
    config, plant, h
        What the page starts with (:func:`tuner.app.sources.load_start`).
    host : str
        Address to bind.
    port : int
        Port; 0 picks a free one.
    ready : callable, optional
        ``ready(url)`` once the server listens (the command line prints the URL).

    Raises
    ------
    InputError
        A bad CONFIG, plant file, host or port (one line, before anything listens).
    """
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import BaseServer
    from bokeh.server.tornado import BokehTornado
    from bokeh.server.util import bind_sockets
    from tornado.httpserver import HTTPServer
    from tornado.ioloop import IOLoop

    from tuner.app.page import Page
    from tuner.app.sources import load_start
    from tuner.errors import InputError

    start = load_start(config, plant, h)
    if not 0 <= port <= 65535:
        raise InputError(f"--port: must be 0 (a free port) to 65535 (got {port})")
    try:
        sockets, port = bind_sockets(host, port)
    except OSError as exc:
        raise InputError(f"--host {host} --port {port}: cannot listen there ({exc.strerror or exc})") \
            from None
    shown = f"[{host}]" if ":" in host else host
    origins = sorted({f"{shown}:{port}", f"localhost:{port}"})

    def page(doc):
        Page(doc, start)

    app = BokehTornado({"/": Application(FunctionHandler(page))},
                       extra_websocket_origins=origins)
    http = HTTPServer(app)
    http.add_sockets(sockets)
    loop = IOLoop.current()
    server = BaseServer(loop, app, http)
    server.start()
    # Ctrl-C and SIGTERM stop the loop from the loop itself: a KeyboardInterrupt raised
    # inside a page's callback (a draw, a compile it deferred) would be caught there by
    # the server's callback handling, and the server would go on running
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in before:
        signal.signal(sig, lambda signum, frame: loop.add_callback_from_signal(loop.stop))
    if ready is not None:
        ready(f"http://{shown}:{port}/")
    try:
        loop.start()
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
        server.stop()
        http.stop()
