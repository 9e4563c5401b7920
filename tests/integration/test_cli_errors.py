"""What a user mistypes gets one clear line naming the culprit and exit status 2, never a
traceback: the real `ez3d` commands, each given something that does not exist or is not what it
should be."""
import subprocess

import pytest

from ..conftest import ez3d_cmd

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("args, words", [
    (["desktop", "--headless", "--avatar", "/nonexistent-avatar", "--frames", "2", "--out", "{tmp}/out"],
     "/nonexistent-avatar: no such file"),
    (["calibrate", "--left", "/nope/*.png", "--right", "/nope/*.png", "--board", "9x6", "--square", "2.5",
      "--out", "{tmp}/c.json"], "no images match --left /nope/*.png"),
    (["replay", "/nonexistent-take.jsonl"], "no take /nonexistent-take.jsonl"),
    (["replay", "../../etc/passwd"], "no take ../../etc/passwd"),
    (["performer", "--out", "{tmp}/p", "--photo", "/etc/hostname", "--frames", "2"], "not a readable image"),
    (["capture", "--source", "files", "--left", "/nope-l.mp4", "--right", "/nope-r.mp4"], "cannot open video /nope-l.mp4"),
    (["track", "/nonexistent-image.jpg", "/nope/*.jpg"], "no such file or folder, and no file matches: /nonexistent-image.jpg, /nope/*.jpg"),
])
def test_a_wrong_path_is_one_clear_line_and_exit_2(tmp_path, args, words):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    out = subprocess.run(ez3d_cmd(*args), capture_output=True, text=True, timeout=120, cwd=tmp_path)
    text = out.stdout + out.stderr
    assert out.returncode == 2, text[-2000:]
    assert words in text and "Traceback" not in text, text[-2000:]
