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


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory, trained_learner):
    """A saved learner and a (barely trained) PPO on goal reaching, for render."""
    from stable_baselines3 import PPO

    import envs

    folder = tmp_path_factory.mktemp("models")
    trained_learner.save(folder / "learner.zip")
    ppo = PPO("MlpPolicy", envs.UavGridEnv(goal="random", speed_control=True), n_steps=64, batch_size=32, seed=0)
    ppo.save(folder / "ppo.zip")
    return folder


def test_render_goal_seeker_and_shielded_ppo(saved_models, tmp_path, capsys):
    from PIL import Image

    learner, ppo = str(saved_models / "learner.zip"), str(saved_models / "ppo.zip")
    png = tmp_path / "seeker.png"
    assert main(["render", learner, "--algo", "goal_seeker", "--map-seed", "3", "--out", str(png)]) == 0
    assert "reached the goal" in capsys.readouterr().out and Image.open(png).size[0] > 100
    gif = tmp_path / "ppo.gif"
    args = ["render", ppo, "--algo", "ppo", "--goal", "2", "12", "--shield", learner, "--steps", "40"]
    assert main([*args, "--out", str(gif)]) == 0
    printed = capsys.readouterr().out
    assert "collisions            0" in printed and "shield interventions" in printed
    assert Image.open(gif).n_frames > 1
    with pytest.raises(SystemExit, match="exists; pass --overwrite"):
        main([*args, "--out", str(gif)])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--out", "flight.jpg"], "--out must end in one of"),
        (["--algo", "ppo"], "MODEL: .* is not a PPO model"),
        (["--goal", "2", "12"], "--goal: the learner alone flies the collision task"),
        (["--goal", "30", "1", "--algo", "goal_seeker"], "goal must be inside the 25 x 25 grid"),
        (["--shield", "missing.zip"], "--shield: missing.zip does not exist"),
    ],
)
def test_render_bad_arguments(saved_models, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match=message):
        main(["render", str(saved_models / "learner.zip"), *args])


def test_render_refuses_a_model_of_other_observations(saved_models, tmp_path):
    with pytest.raises(SystemExit, match="pass --goal for a model trained on goal reaching"):
        main(["render", str(saved_models / "ppo.zip"), "--algo", "ppo", "--out", str(tmp_path / "x.png")])
