"""The README's picture: a bag played to the Foxglove web app with the shipped layout.

Usage: ``.venv/bin/python tests/support/foxglove_screenshot.py BAG OUTPUT.png`` (after ``make
foxglove-app``). The bag is served as ``flexlink bag serve`` serves it (in simulated time, at
rate 1, once the app has subscribed), the headless app draws it (support/foxglove_browser.py),
and the page is captured when the play is over.
"""

import json
from pathlib import Path
import sys
import time

from foxglove_browser import app_missing, AppServer, Browser, LAYOUT

#: Topics the layout's panels subscribe to.
SUBSCRIBED = 7
#: Drawing time left to the app after the last message [s].
SETTLE_S = 8.0
#: The first-use hint of the 3D panel, closed before the picture.
_CLOSE_HINT = '''(() => {
  const buttons = [...document.querySelectorAll('[data-testid="CloseIcon"]')]
      .map((icon) => icon.closest("button")).filter((b) => b &&
          b.parentElement.innerText.includes("Open settings to"));
  buttons.forEach((b) => b.click());
  return buttons.length;
})()'''


def main(argv=None):
    """Play ``BAG`` to the app and write the screenshot to ``OUTPUT.png``; exit code."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.split('\n\n')[1], file=sys.stderr)
        return 2
    missing = app_missing()
    if missing:
        print(missing, file=sys.stderr)
        return 2
    from flexlink_msgs_py.bag.metadata import bag_info
    from flexlink_msgs_py.foxglove.stream import bag_channels, FoxgloveStream, play_bag
    bag, output = Path(argv[0]), Path(argv[1])
    stream = FoxgloveStream(bag_channels(bag_info(bag)), port=0)
    app = AppServer()
    browser = Browser(width=1600, height=900, timeout=120)
    try:
        browser.open_app(app.url, stream.url, json.loads(LAYOUT.read_text()))
        deadline = time.monotonic() + 300
        while stream.stats()['subscriptions'] < SUBSCRIBED:
            if time.monotonic() > deadline:
                raise SystemExit(f'the app did not subscribe: {browser.console[-10:]}')
            time.sleep(0.2)
        served = play_bag(stream, bag, rate=1.0)
        time.sleep(SETTLE_S)
        if not browser.evaluate(_CLOSE_HINT):
            print('(the hint of the 3D panel was not found)', file=sys.stderr)
        time.sleep(0.5)
        output.write_bytes(browser.screenshot())
        print(f'{served} messages played; {output}')
    finally:
        browser.close()
        app.close()
        stream.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
