"""Capture (app/viewer/capture.py): a render over white, and a recording's standalone page. Recording
and snapshots of a live viewer: tests/test_viewer.py and tests/test_viewer_browser.py."""

import base64

import numpy as np

from flowsim_app.viewer import on_white, recording_html


def test_a_transparent_render_is_shown_over_white():
    image = np.zeros((2, 2, 4), np.uint8)
    image[0, 0] = (10, 20, 30, 255)  # opaque: as is
    image[1, 1] = (0, 0, 0, 0)  # transparent: white
    out = on_white(image)
    assert out.shape == (2, 2, 3) and tuple(out[0, 0]) == (10, 20, 30) and tuple(out[1, 1]) == (255, 255, 255)
    rgb = np.zeros((2, 2, 3), np.uint8)
    assert on_white(rgb) is rgb  # no alpha: unchanged


def test_a_recording_page_embeds_the_recording_in_viser_s_client():
    data = b"\x00recording\xff"
    page = recording_html(data)
    assert page is not None and page.index("__VISER_EMBED_DATA__") < page.index("</head>")
    assert f'"{base64.b64encode(data).decode("ascii")}"' in page
