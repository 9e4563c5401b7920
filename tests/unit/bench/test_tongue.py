"""``ez3d bench tongue``: its figures on the Twente frames hang together (each pair's fused and
calibrated tongueOut weight orders the moments as the frames show them) and its table prints."""
import argparse

from ez3d.bench import tongue as B

from tests.conftest import needs_model, shared_data


@needs_model
def test_bench_tongue_on_twente(tmp_path, capsys):
    folder = shared_data("stereo-faces-twente")
    out = B.measure(folder, repeat=2)
    assert len(out["frames"]) == 15 and all(f["ok"] for f in out["frames"].values())
    for pair, by in out["pairs"].items():                 # LM, MR: calibrated on neutral_b, so it is 0
        assert by["neutral_b"]["weight"] == 0.0, pair
        assert by["tongue_out"]["weight"] > by["tongue_left"]["weight"] > max(by["smile"]["weight"], by["neutral_a"]["weight"]) + 0.2, pair
    assert out["ms_per_view"]["runs"] == 6 and out["ms_per_view"]["p50"] > 0
    args = argparse.Namespace(folder=folder, repeat=1, json=tmp_path / "t.json")
    assert B.run(args) == 0 and (tmp_path / "t.json").exists()
    assert "| LM fused / weight |" in capsys.readouterr().out
