"""`python -m eval.video` writes playable MP4s (the `video` extra; skipped without it)."""

from __future__ import annotations

import pytest

pytest.importorskip("imageio")
pytest.importorskip("imageio_ffmpeg")

import imageio.v2 as imageio  # noqa: E402

from tunnelflight.eval.video import main  # noqa: E402


def _frames(path):
    reader = imageio.get_reader(path)
    frames = [f for f in reader.iter_data()]  # (its len() is inf: no list(reader))
    meta = reader.get_meta_data()
    reader.close()
    return frames, meta


def test_one_video_to_a_file(tmp_path, capsys):
    out = tmp_path / "clip.mp4"
    assert main(["--task", "hover", "--policy", "naive_mpc", "--seed", "0", "--steps", "8",
                 "--out", str(out)]) == 0
    frames, meta = _frames(out)
    assert len(frames) == 9  # the reset frame and one per step
    assert frames[0].shape == (320, 800, 3) and meta["fps"] == 10.0
    assert frames[0].std() > 0 and abs(frames[0].astype(int) - frames[-1]).max() > 0
    assert "wrote" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]  # no temporary left


def test_several_seeds_to_a_folder(tmp_path):
    assert main(["--task", "proximity", "--policy", "naive_mpc", "--seed", "0,1", "--steps", "3",
                 "--fps", "5", "--out", str(tmp_path / "videos")]) == 0
    names = sorted(p.name for p in (tmp_path / "videos").iterdir())
    assert names == ["proximity_naive_mpc_seed0.mp4", "proximity_naive_mpc_seed1.mp4"]
    assert _frames(tmp_path / "videos" / names[0])[1]["fps"] == 5.0


@pytest.mark.parametrize("argv, message", [
    (["--seed", "0,1", "--out", "x.mp4"], "names one file"),
    (["--policy", "bogus"], "controller name must be one of"),
    (["--steps", "0"], "--steps must be >= 1"),
    (["--env-kwargs", '{"task": "hover"}'], "without 'task'"),
])
def test_bad_arguments_are_one_line_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as err:
        main(argv)
    assert err.value.code == 2 and message in capsys.readouterr().err
