"""The Foxglove web app, headless, draws a run served by flexlink with the shipped layout.

A short run of case (a) is recorded by ``flexlink run`` (one process); its bag is served by a
:class:`~flexlink_msgs_py.foxglove.stream.FoxgloveStream` (what ``flexlink bag serve`` runs)
to the Foxglove web app (``@foxglove/studio-base``, tests/foxglove_app, installed by ``make
foxglove-app``) in a headless Chromium, opened with the layout of the controller package's
share/ (support/foxglove_browser.py). The tip plot is read off a screenshot twice: once the app
has subscribed and nothing was sent (its plot area, legend aside, has no pixel that is not
grey: no series drawn), and once the bag was played (the tip's and x_d's lines in their
colours across it). Skipped, saying why, where Chromium or the app is not installed.
"""

import json
import os
import subprocess
import threading
import time

import pytest

from support.foxglove_browser import app_missing, AppServer, Browser, coloured_pixels, LAYOUT
from support.rosgraph import executable, wait_for

pytestmark = pytest.mark.skipif(app_missing() is not None, reason=str(app_missing()))

SCENARIO = 'case_a.yaml'
DURATION_S = '1.0'
#: The plot read off the screenshot (tip x, x_d and the wall).
PANEL = 'Plot!tip'
#: Topics the layout's panels subscribe to (the plots' and the 3D panel's).
SUBSCRIBED = {'/tip_state', '/desired_tip', '/viewer/wall', '/contact_wrench', '/command',
              '/modal_states', '/beam_marker'}
#: Coloured pixels the tip's and x_d's lines over one second of the plot's five give at
#: least (two lines of 1 to 2 px across a fifth of its width of about 680 px).
DRAWN_PIXELS = 150
#: Wall time for the app to load and connect [s] (its bundle is 56 MB of JavaScript).
LOAD_TIMEOUT_S = 240


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp('browser') / 'run'
    repo = LAYOUT.parents[4]
    run = subprocess.run(
        [executable('flexlink'), 'run', str(repo / 'scenarios' / SCENARIO), '--duration',
         DURATION_S, '--output', str(folder), '--no-figures', '--timeout', '300',
         '--domain-id', os.environ['ROS_DOMAIN_ID']], cwd=repo, capture_output=True,
        text=True, timeout=360)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return folder / 'bag'


#: The plot's drawing area and the floating legend over it, as DOM rectangles.
_REGIONS = f'''(() => {{
  const panel = document.querySelector(`[data-testid="panel-mouseenter-container {PANEL}"]`);
  if (!panel) return null;
  const canvas = [...panel.querySelectorAll("canvas")].sort((a, b) =>
      b.clientWidth * b.clientHeight - a.clientWidth * a.clientHeight)[0];
  if (!canvas || canvas.clientWidth < 100) return null;
  const box = (e) => {{ const r = e.getBoundingClientRect();
                        return {{x: r.x, y: r.y, width: r.width, height: r.height}}; }};
  const legends = [...panel.querySelectorAll("*")].filter((e) => e.innerText &&
      e.innerText.includes("tip x") && e.innerText.includes("wall") && e !== panel &&
      !e.contains(canvas));
  legends.sort((a, b) => box(a).width * box(a).height - box(b).width * box(b).height);
  return {{plot: box(canvas), legend: legends.length ? box(legends[0]) : null}};
}})()'''


def _tip_pixels(browser):
    """The screenshot and its coloured pixels in the tip plot's area, legend aside."""
    regions = browser.wait_for(_REGIONS, 30, 'the tip plot')
    exclude = [regions['legend']] if regions['legend'] else []
    png = browser.screenshot()
    return png, coloured_pixels(png, regions['plot'], exclude=exclude)


def test_the_app_draws_the_served_run_in_the_shipped_layout(bag, tmp_path):
    from flexlink_msgs_py.bag.metadata import bag_info
    from flexlink_msgs_py.foxglove.stream import bag_channels, FoxgloveStream, play_bag
    layout = json.loads(LAYOUT.read_text())
    stream = FoxgloveStream(bag_channels(bag_info(bag)), port=0)
    app = AppServer()
    browser = None
    try:
        browser = Browser()
        browser.open_app(app.url, stream.url, layout)
        # connected and subscribed: the layout's topics are asked for
        wait_for(lambda: stream.stats()['subscriptions'] >= len(SUBSCRIBED),
                 f'the app subscribing (page console: {browser.console[-5:]})',
                 timeout=LOAD_TIMEOUT_S)
        png, silent = _tip_pixels(browser)
        (tmp_path / 'silent.png').write_bytes(png)
        assert silent == 0, f'{silent} coloured pixels in the plot before anything was sent'
        played = []
        player = threading.Thread(target=lambda: played.append(play_bag(stream, bag, rate=1.0)))
        player.start()
        player.join(120)
        assert played and played[0] > 0
        deadline = time.monotonic() + 60  # the app draws at its own pace
        while True:
            png, drawn = _tip_pixels(browser)
            if drawn >= DRAWN_PIXELS or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        (tmp_path / 'played.png').write_bytes(png)
        assert drawn >= DRAWN_PIXELS, (drawn, browser.console[-10:], str(tmp_path))
    finally:
        if browser is not None:
            browser.close()
        app.close()
        stream.close()
