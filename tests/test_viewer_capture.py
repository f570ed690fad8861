"""Capture (app/viewer/capture.py): a render over white, and a recording's standalone page. Recording
and snapshots of a live viewer: tests/test_viewer.py and tests/test_viewer_browser.py."""

import base64

import numpy as np
import pytest

from flowsim_app.viewer import on_white, recording_html
from flowsim_app.viewer.capture import SLUG_LENGTH, claim, slug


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


# file names: a slug of the scene's name, inside the output folder, never overwriting


@pytest.mark.parametrize("name, stem", [("channel-circle", "channel-circle"), ("../../x", "x"), ("/etc/passwd", "etc-passwd"),
                                        ("..", "scene"), ("", "scene"), (".hidden", "hidden"), ("a b\\c\nd", "a-b-c-d")])
def test_a_file_name_is_a_slug_of_the_scene_s_name(name, stem):
    assert slug(name) == stem
    assert len(slug("x" * 1000)) == SLUG_LENGTH


def test_claimed_names_never_overwrite_and_stay_in_the_folder(tmp_path):
    """Before: two recordings in the same second had one name, and the second overwrote the first."""
    out = tmp_path / "out"
    first = claim(out, "../scene-20250101-000000", (".viser", ".html"))
    second = claim(out, "../scene-20250101-000000", (".viser", ".html"))
    assert [p.name for p in first] == ["scene-20250101-000000.viser", "scene-20250101-000000.html"]
    assert [p.name for p in second] == ["scene-20250101-000000-2.viser", "scene-20250101-000000-2.html"]
    (out / "only.html").write_text("someone's")  # one of the pair taken: the pair moves on together
    assert [p.name for p in claim(out, "only", (".viser", ".html"))] == ["only-2.viser", "only-2.html"]
    assert (out / "only.html").read_text() == "someone's" and not (out / "only.viser").exists()
    target = tmp_path / "elsewhere.png"
    (out / "link.png").symlink_to(target)  # a link out of the folder holds its name
    assert claim(out, "link", (".png",))[0].name == "link-2.png" and not target.exists()
    assert all(p.parent == out.resolve() for p in out.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
