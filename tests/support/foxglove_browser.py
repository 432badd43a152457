"""The Foxglove web app in a headless Chromium, driven through the DevTools protocol.

The app is ``@foxglove/studio-base`` (MPL-2.0), installed by ``make foxglove-app`` into
``tests/foxglove_app/node_modules`` (git-ignored) from the committed ``package.json`` and
``package-lock.json``; ``tests/foxglove_app/index.html`` hosts it (one Foxglove WebSocket data
source, the layout the page is given). :class:`AppServer` serves that folder over HTTP,
:class:`Browser` starts Chromium headless and talks to it over its DevTools WebSocket
(``websockets``, the same library as the protocol client): open the page with a layout, wait,
evaluate JavaScript, take a screenshot. :func:`coloured_pixels` counts the pixels of a
region of the screenshot that are not grey (a plot's series).

Used by ``tests/test_foxglove_browser.py`` and by ``tests/support/foxglove_screenshot.py`` (the
README's picture).
"""

import base64
import functools
import http.server
import io
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import tempfile
import threading
import time

from websockets.sync.client import connect

__all__ = ['APP_DIR', 'app_missing', 'chromium_path', 'AppServer', 'Browser', 'coloured_pixels',
           'LAYOUT']

#: The host page and its packages.
APP_DIR = Path(__file__).resolve().parents[1] / 'foxglove_app'
#: The app's bundle (present once ``make foxglove-app`` ran).
BUNDLE = APP_DIR / 'node_modules' / '@foxglove' / 'studio-base' / 'assets' / 'index.js'
#: The layout the package ships.
LAYOUT = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / \
    'flexlink_impedance_controller' / 'foxglove' / 'flexlink.json'
_CHROMIUM_NAMES = ('chromium', 'chromium-browser', 'google-chrome', 'google-chrome-stable')
_DEVTOOLS = re.compile(r'DevTools listening on (ws://\S+)')


def chromium_path():
    """The Chromium executable (``$CHROMIUM`` or the first on PATH), or None."""
    given = os.environ.get('CHROMIUM')
    if given:
        return shutil.which(given)
    for name in _CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def app_missing():
    """Why the browser test cannot run here (one line), or None when it can."""
    if chromium_path() is None:
        return ('no Chromium on PATH (chromium, chromium-browser, google-chrome or $CHROMIUM); '
                '`make foxglove-app` installs it with apt-get')
    if not BUNDLE.is_file():
        return (f'the Foxglove app is not installed ({BUNDLE.relative_to(APP_DIR.parent)} '
                'absent): run `make foxglove-app`')
    return None


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 (the base class's name)
        pass


class AppServer:
    """The app folder over HTTP on 127.0.0.1 (any free port), in a thread of its own."""

    def __init__(self, directory=APP_DIR):
        handler = functools.partial(_QuietHandler, directory=str(directory))
        self.httpd = http.server.ThreadingHTTPServer(('127.0.0.1', 0), handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self):
        """The host page's address."""
        return f'http://127.0.0.1:{self.httpd.server_address[1]}/index.html'

    def close(self):
        """Stop serving."""
        self.httpd.shutdown()
        self.httpd.server_close()


class Browser:
    """A headless Chromium with one page, driven over the DevTools protocol.

    Parameters
    ----------
    width, height : int
        The page's viewport [px].
    timeout : float
        For start-up and for each command [s].

    Attributes
    ----------
    console : list of str
        The page's console messages and uncaught exceptions, in order (for diagnostics).
    """

    def __init__(self, width=1600, height=900, timeout=60.0):
        executable = chromium_path()
        if executable is None:
            raise RuntimeError(app_missing())
        self.timeout = timeout
        self.console = []
        self._profile = tempfile.mkdtemp(prefix='flexlink-chromium-')
        self.process = subprocess.Popen(
            [executable, '--headless=new', '--no-sandbox', '--disable-gpu',
             '--disable-dev-shm-usage', '--no-first-run', '--no-default-browser-check',
             '--disable-extensions', '--disable-background-networking', '--mute-audio',
             '--hide-scrollbars', f'--window-size={width},{height}',
             # a page in the background gets no animation frames: the app's data waits on them
             '--disable-renderer-backgrounding', '--disable-background-timer-throttling',
             '--disable-backgrounding-occluded-windows',
             '--remote-debugging-port=0', '--remote-debugging-address=127.0.0.1',
             f'--user-data-dir={self._profile}', 'about:blank'],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        try:
            url = self._devtools_url()
            self.ws = connect(url, max_size=None, open_timeout=timeout, legacy=True)
            self._next = 0
            target = self.command('Target.createTarget', url='about:blank')['targetId']
            self.session = self.command('Target.attachToTarget', targetId=target,
                                        flatten=True)['sessionId']
            for domain in ('Page', 'Runtime'):
                self.command(f'{domain}.enable', session=True)
            self.command('Emulation.setDeviceMetricsOverride', session=True, width=width,
                         height=height, deviceScaleFactor=1, mobile=False)
            self.command('Emulation.setFocusEmulationEnabled', session=True, enabled=True)
            self.command('Page.bringToFront', session=True)
        except BaseException:
            self.close()
            raise

    def _devtools_url(self):
        deadline = time.monotonic() + self.timeout
        lines = []
        while time.monotonic() < deadline:
            line = self.process.stderr.readline()
            if not line:
                if self.process.poll() is not None:
                    break
                continue
            lines.append(line)
            found = _DEVTOOLS.search(line)
            if found:
                # the rest of its log is not read: let it go nowhere
                threading.Thread(target=self._discard_stderr, daemon=True).start()
                return found.group(1)
        raise RuntimeError('Chromium gave no DevTools address: ' + ''.join(lines)[-2000:])

    def _discard_stderr(self):
        for _ in self.process.stderr:
            pass

    def command(self, method, session=False, **params):
        """Send one DevTools command and return its result (dict); RuntimeError on an error."""
        self._next += 1
        message = {'id': self._next, 'method': method, 'params': params}
        if session:
            message['sessionId'] = self.session
        self.ws.send(json.dumps(message))
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise RuntimeError(f'{method}: no answer within {self.timeout:g} s')
            reply = json.loads(self.ws.recv(timeout=remaining))
            if reply.get('id') == self._next:
                if 'error' in reply:
                    raise RuntimeError(f'{method}: {reply["error"]}')
                return reply.get('result', {})
            self._event(reply)

    def _event(self, event):
        method = event.get('method')
        params = event.get('params', {})
        if method == 'Runtime.consoleAPICalled':
            text = ' '.join(str(a.get('value', a.get('description', ''))) for a in
                            params.get('args', []))
            self.console.append(f'{params.get("type")}: {text}')
        elif method == 'Runtime.exceptionThrown':
            details = params.get('exceptionDetails', {})
            self.console.append('exception: ' + str(details.get('exception', {}).get(
                'description', details.get('text'))))

    def open(self, url, before_load=None):
        """Navigate to ``url``; ``before_load`` (JavaScript) runs in the page before its
        scripts."""
        if before_load:
            self.command('Page.addScriptToEvaluateOnNewDocument', session=True,
                         source=before_load)
        self.command('Page.navigate', session=True, url=url)

    def open_app(self, app_url, ws_url, layout):
        """Open the host page connected to ``ws_url`` with ``layout`` (a dict)."""
        from urllib.parse import quote
        self.open(f'{app_url}?ds=foxglove-websocket&ds.url={quote(ws_url, safe="")}',
                  before_load=f'window.flexlinkLayout = {json.dumps(layout)};')

    def evaluate(self, expression):
        """The value of a JavaScript expression in the page (awaited if a promise)."""
        result = self.command('Runtime.evaluate', session=True, expression=expression,
                              returnByValue=True, awaitPromise=True)
        if 'exceptionDetails' in result:
            raise RuntimeError(f'{expression}: {result["exceptionDetails"]}')
        return result['result'].get('value')

    def wait_for(self, expression, timeout=60.0, what=None):
        """Poll ``expression`` until it is truthy and return its value; AssertionError after
        ``timeout`` [s], with the page's last console lines."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f'{what or expression}: not within {timeout:g} s; page '
                                     f'console: {self.console[-10:]}')
            time.sleep(0.25)

    def screenshot(self):
        """The viewport as PNG bytes."""
        data = self.command('Page.captureScreenshot', session=True, format='png')['data']
        return base64.b64decode(data)

    def close(self):
        """End Chromium and remove its profile."""
        ws = getattr(self, 'ws', None)
        if ws is not None:
            try:
                ws.close()
            except Exception:  # already gone
                pass
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        shutil.rmtree(self._profile, ignore_errors=True)


def coloured_pixels(png, rect, exclude=(), spread=60):
    """Pixels that are not a shade of grey inside ``rect`` of a screenshot.

    The app draws a plot's background, grid, axes and tick labels in greys and its series in
    colours: the count is that of the series' pixels (a grey series is not counted).

    Parameters
    ----------
    png : bytes
    rect : dict
        ``x``, ``y``, ``width``, ``height`` [px] (a DOM bounding rectangle).
    exclude : sequence of dict
        Rectangles inside ``rect`` not counted (a legend drawn over the plot).
    spread : int
        Least difference between a pixel's largest and smallest channel (0..255) that
        counts as a colour (anti-aliased edges of grey text stay below it).

    Returns
    -------
    int
    """
    import matplotlib.image as mpimg
    import numpy as np
    image = (mpimg.imread(io.BytesIO(png), format='png')[..., :3] * 255).round().astype(int)
    mask = np.zeros(image.shape[:2], dtype=bool)
    x0, y0 = int(rect['x']), int(rect['y'])
    mask[y0:y0 + int(rect['height']), x0:x0 + int(rect['width'])] = True
    for other in exclude:
        ex, ey = int(other['x']), int(other['y'])
        mask[max(ey, 0):ey + int(other['height']) + 1, max(ex, 0):ex + int(other['width']) + 1] \
            = False
    coloured = image.max(axis=-1) - image.min(axis=-1) >= spread
    return int(np.count_nonzero(coloured & mask))
