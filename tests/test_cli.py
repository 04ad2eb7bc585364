import pytest

from sb3_adverse.cli import main


def test_train_then_evaluate(tmp_path, capsys):
    out = tmp_path / "model.zip"
    assert main(["train", "--events", "2", "--out", str(out), "--tensorboard-log", str(tmp_path / "tb")]) == 0
    printed = capsys.readouterr().out
    assert "collision events learned          2" in printed and "misclassified" in printed
    assert out.is_file() and (tmp_path / "tb" / "AdverseEventLearner_1").is_dir()
    with pytest.raises(SystemExit, match="exists; pass --overwrite"):
        main(["train", "--events", "1", "--out", str(out)])
    assert main(["evaluate", str(out), "--maps", "2", "--steps", "50"]) == 0
    printed = capsys.readouterr().out
    assert "collisions per 1000 steps" in printed and "100 steps from random starts" in printed


def test_bad_paths(tmp_path):
    with pytest.raises(SystemExit, match="MODEL: .* does not exist"):
        main(["evaluate", str(tmp_path / "missing.zip")])
    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    with pytest.raises(SystemExit, match="is not a saved AdverseEventLearner model"):
        main(["evaluate", str(bad)])
    with pytest.raises(SystemExit, match="--map: .* is neither"):
        main(["train", "--map", str(tmp_path / "nomap.txt"), "--out", str(tmp_path / "m.zip")])
