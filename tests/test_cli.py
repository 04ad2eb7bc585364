import pytest

import envs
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


def test_train_among_movers_and_behind_noise(tmp_path, capsys):
    out = tmp_path / "movers.zip"
    argv = ["train", "--timesteps", "600", "--movers", "2", "--sensor-noise", "0.05", "--tensorboard-log", ""]
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "settings; 2 movers, sensor noise 0.05)" in printed and "crashes while learning" in printed
    assert f"flights on unseen maps            sb3-adverse evaluate {out}\n" in printed
    from sb3_adverse import AdverseEventLearner

    model = AdverseEventLearner.load(out)
    assert model.get_env() is None and model.num_timesteps == 600
    assert model.training_world == {"movers": 2, "mover_speed": 1, "sensor_noise": 0.05}


def flight_figures(printed: str) -> list[str]:
    """The flights' figures in a printed table, spaces aside (train's and evaluate's columns differ in width)."""
    rows = [line for line in printed.splitlines() if line.startswith(("  collisions per", "  forward fraction"))]
    return [" ".join(row.split()) for row in rows]


def test_evaluate_flies_the_world_the_model_learned_in_unless_told(tmp_path, capsys):
    out = tmp_path / "movers.zip"
    argv = ["train", "--timesteps", "400", "--movers", "3", "--sensor-noise", "0.1", "--tensorboard-log", ""]
    assert main([*argv, "--out", str(out)]) == 0
    capsys.readouterr()
    flights = ["--maps", "2", "--steps", "200"]
    assert main(["evaluate", str(out), *flights]) == 0
    by_default = capsys.readouterr().out
    assert "3 movers, sensor noise 0.1: the world it learned in)" in by_default
    assert main(["evaluate", str(out), *flights, "--movers", "3", "--sensor-noise", "0.1"]) == 0
    assert flight_figures(capsys.readouterr().out) == flight_figures(by_default)
    assert main(["evaluate", str(out), *flights, "--movers", "0"]) == 0
    static_movers = capsys.readouterr().out
    assert "0 movers, sensor noise 0.1: as given; it learned among 3 movers, sensor noise 0.1)" in static_movers
    assert main(["evaluate", str(out), *flights, "--movers", "0", "--sensor-noise", "0"]) == 0
    assert "0 movers, sensor noise 0.0: as given; it learned among 3 movers" in capsys.readouterr().out


def test_evaluate_flies_a_static_world_for_a_zip_that_does_not_say_its_world(
    tmp_path, capsys, trained_learner, zip_saved_before
):
    trained_learner.save(tmp_path / "new.zip")
    dropped = zip_saved_before(tmp_path / "new.zip", tmp_path / "old.zip", "training_world")
    assert dropped == {"training_world": {"movers": 0, "mover_speed": 1, "sensor_noise": 0.0}}
    assert main(["evaluate", str(tmp_path / "old.zip"), "--maps", "1", "--steps", "20"]) == 0
    printed = capsys.readouterr().out
    assert "0 movers, sensor noise 0.0: a static world: the zip does not say which world the model learned in)" in (
        printed
    )


def test_bad_paths(tmp_path):
    with pytest.raises(SystemExit, match="MODEL: .* does not exist"):
        main(["evaluate", str(tmp_path / "missing.zip")])
    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    with pytest.raises(SystemExit, match="is not a saved AdverseEventLearner model"):
        main(["evaluate", str(bad)])
    with pytest.raises(SystemExit, match="--map: .* is neither"):
        main(["train", "--map", str(tmp_path / "nomap.txt"), "--out", str(tmp_path / "m.zip")])


def test_a_learner_of_three_beams_is_evaluated_by_its_flights_and_rendered_on_its_beams(tmp_path, capsys):
    import envs
    from sb3_adverse import AdverseEventLearner

    path = tmp_path / "b3.zip"
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, beams=3)
    AdverseEventLearner("LstmCollisionPolicy", env, seed=0).learn(300).save(path)
    assert main(["evaluate", str(path), "--maps", "2", "--steps", "20", "--movers", "4"]) == 0
    printed = capsys.readouterr().out
    assert "none: the cube holds one beam's events, and this model reads 3 beams" in printed
    assert "collisions per 1000 steps" in printed and "4 movers, sensor noise 0.0" in printed
    out = tmp_path / "b3.png"
    assert main(["render", str(path), "--steps", "5", "--out", str(out)]) == 0  # the model's 3 beams
    assert out.is_file()
    with pytest.raises(SystemExit, match="--beams: MODEL reads 3 beams; pass --beams 3 or leave it out"):
        main(["render", str(path), "--beams", "7", "--out", str(tmp_path / "b7.png")])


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
    escape = tmp_path / "escape.png"
    seeker = ["--map-seed", "3", "--beams", "3", "--out", str(escape)]
    assert main(["render", learner, "--algo", "map_seeker", *seeker]) == 0
    assert "reached the goal" in capsys.readouterr().out and Image.open(escape).size[0] > 100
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
        (["--beams", "3"], "--beams: MODEL reads 1 beam, and only goal_seeker, bug_seeker, map_seeker fly"),
        (["--goal", "2", "12"], "--goal: the learner alone flies the collision task"),
        (["--goal", "30", "1", "--algo", "goal_seeker"], "goal must be inside the 25 x 25 grid"),
        (["--shield", "missing.zip"], "--shield: missing.zip does not exist"),
        (
            ["--side-tie", "shorter"],
            "--side-tie: only --algo bug_seeker breaks a tie between sides, got --algo adverse",
        ),
    ],
)
def test_render_bad_arguments(saved_models, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match=message):
        main(["render", str(saved_models / "learner.zip"), *args])


def test_render_refuses_a_model_of_other_observations_and_says_which_options_fit(saved_models, tmp_path, capsys):
    from stable_baselines3 import PPO

    import envs

    with pytest.raises(SystemExit, match=r"gives \(4,\): pass --beams 1 --goal random \(or ROW COL\)$"):
        main(["render", str(saved_models / "ppo.zip"), "--algo", "ppo", "--out", str(tmp_path / "x.png")])
    PPO("MlpPolicy", envs.UavGridEnv(beams=3, speed_control=True), n_steps=64, batch_size=32).save(tmp_path / "b3")
    argv = ["render", str(tmp_path / "b3.zip"), "--algo", "ppo", "--out", str(tmp_path / "b3.png")]
    with pytest.raises(SystemExit, match=r"shape \(10,\), .* gives \(4,\): pass --beams 3 without --goal$"):
        main(argv)
    assert main([*argv, "--beams", "3"]) == 0


def test_train_by_timesteps_prints_the_audits_and_the_crashes_to_a_perfect_cube(tmp_path, capsys):
    out = tmp_path / "model.zip"
    args = ["train", "--timesteps", "900", "--eval-freq", "300", "--out", str(out), "--tensorboard-log", ""]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "Learning 900 env steps" in printed
    assert [line.split("|")[0].split() for line in printed.splitlines() if line.startswith("steps ")] == [
        ["steps", "300"],
        ["steps", "600"],
        ["steps", "900"],
    ]
    assert "env steps (movements)             900" in printed and "first audit with 0 misclassified" in printed


def test_train_on_three_beams_is_audited_by_held_out_flights(tmp_path, capsys, tensorboard_tags):
    out, logs = tmp_path / "b3.zip", tmp_path / "tb"
    args = ["train", "--beams", "3", "--movers", "2", "--timesteps", "600", "--eval-freq", "300"]
    assert main([*args, "--out", str(out), "--tensorboard-log", str(logs)]) == 0
    printed = capsys.readouterr().out
    assert "Learning 600 env steps on the default map (seed 0, AdverseEventLearner settings; 2 movers" in printed
    assert "sensor noise 0.0; 3 beams)" in printed
    audits = [line for line in printed.splitlines() if line.startswith("steps ")]
    assert [line.split("|")[0].split() for line in audits] == [["steps", "300"], ["steps", "600"]]
    assert all("held-out collisions per 1000 steps" in line and "(5 maps x 500 steps)" in line for line in audits)
    assert "none: the cube holds one beam's events, and this model reads 3 beams" in printed
    assert "10000 steps from random starts, random 25 x 25 maps, 2 movers, sensor noise 0.0" in printed
    assert f"the same flights again       sb3-adverse evaluate {out}\n" in printed
    assert "misclassified" not in printed
    assert {"eval/collisions_per_1000_steps", "eval/forward_fraction"} <= tensorboard_tags(logs)
    final = [line for line in printed.splitlines() if line.startswith("  collisions per 1000 steps")]
    assert main(["evaluate", str(out)]) == 0  # the command the table gives: the same figure
    assert (
        final[0].split()[-1]
        == [line for line in capsys.readouterr().out.splitlines() if line.startswith("  collisions per 1000 steps")][
            0
        ].split()[-1]
    )
    from sb3_adverse import AdverseEventLearner

    assert AdverseEventLearner.load(out).policy.beams == 3


def test_train_counts_a_cube_perfect_only_at_the_final_audit(tmp_path, capsys):
    argv = ["train", "--timesteps", "4000", "--eval-freq", "3000", "--tensorboard-log", ""]
    assert main([*argv, "--out", str(tmp_path / "m.zip")]) == 0
    printed = capsys.readouterr().out
    assert "(0 of 24000 misclassified)" in printed and "steps    3000 |" in printed  # the audit at 3000 was not
    assert (
        "first audit with 0 misclassified  after 10 crashes, 4,000 env steps, 10 collision events (the final audit)"
        in (printed)
    )


def test_train_thesis_learns_the_presets_events_unless_told(monkeypatch, tmp_path):
    from sb3_adverse import cli

    budgets = []

    def learn(self, total_timesteps, callback=None, **kwargs):
        budgets.append((total_timesteps, self.max_collision_events))
        return self

    monkeypatch.setattr(cli.AdverseEventLearner, "learn", learn)
    for extra in ([], ["--events", "7"]):
        out = tmp_path / f"m{len(extra)}.zip"
        assert main(["train", "--thesis", *extra, "--out", str(out), "--tensorboard-log", ""]) == 0
    assert budgets == [(cli.EVENTS_TIMESTEPS, 100), (cli.EVENTS_TIMESTEPS, 7)]


def test_train_never_replaces_a_model_created_while_it_learned(monkeypatch, tmp_path):
    from sb3_adverse import cli

    out = tmp_path / "model.zip"

    def learn(self, total_timesteps, callback=None, **kwargs):
        out.write_bytes(b"someone else's model")  # another run finished first
        return self

    monkeypatch.setattr(cli.AdverseEventLearner, "learn", learn)
    with pytest.raises(SystemExit, match="created by someone else while this run learned"):
        main(["train", "--out", str(out), "--tensorboard-log", ""])
    assert out.read_bytes() == b"someone else's model"


def test_train_checks_that_out_is_writable_before_learning(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit, match="--out: cannot write to"):
        main(["train", "--out", str(blocker / "sub" / "model.zip"), "--tensorboard-log", ""])


def test_a_refused_run_leaves_no_folder_it_would_have_written_in(tmp_path):
    out, logs = tmp_path / "new" / "a" / "m.zip", tmp_path / "tb" / "x"
    with pytest.raises(SystemExit, match="--sensor-noise: sensor_noise must be a probability"):
        main(["train", "--out", str(out), "--tensorboard-log", str(logs), "--sensor-noise", "5"])
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    main(["train", "--timesteps", "10", "--out", str(out), "--tensorboard-log", str(logs)])
    assert out.is_file() and logs.is_dir()  # made by the writes, when there is something to write


def test_render_draws_a_flight_among_random_movers(tmp_path, trained_learner, capsys):
    trained_learner.save(tmp_path / "learner.zip")
    out = tmp_path / "movers.png"
    assert main(["render", str(tmp_path / "learner.zip"), "--movers", "3", "--steps", "20", "--out", str(out)]) == 0
    assert out.stat().st_size > 0
    with pytest.raises(SystemExit) as error:
        main(["render", str(tmp_path / "learner.zip"), "--movers", "10000", "--out", str(tmp_path / "x.png")])
    assert error.value.code == 2 and "--movers: movers must be at most" in capsys.readouterr().err


def test_render_a_bug_seeker_with_either_side_tie(saved_models, tmp_path, capsys, monkeypatch):
    import inspect

    from PIL import Image

    import sb3_adverse.agents as agents
    from sb3_adverse import BugSeeker

    flown_with = []

    class Recorded(BugSeeker):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            flown_with.append(self.side_tie)

    monkeypatch.setattr(agents, "BugSeeker", Recorded)  # as the CLI imports it
    learner = str(saved_models / "learner.zip")
    for side_tie in ("longer", "shorter", None):
        out = tmp_path / f"{side_tie}.png"
        args = ["--map-seed", "3", "--beams", "7", *(["--side-tie", side_tie] if side_tie else []), "--out", str(out)]
        assert main(["render", learner, "--algo", "bug_seeker", *args]) == 0
        assert "reached the goal" in capsys.readouterr().out and Image.open(out).size[0] > 100
    default = inspect.signature(BugSeeker).parameters["side_tie"].default  # without --side-tie, BugSeeker's own
    assert flown_with == ["longer", "shorter", default]
    with pytest.raises(SystemExit) as error:
        main(["render", learner, "--algo", "bug_seeker", "--side-tie", "nearer", "--out", str(tmp_path / "x.png")])
    assert error.value.code == 2 and "invalid choice: 'nearer'" in capsys.readouterr().err


def test_render_flies_a_seeker_to_the_goal_its_map_marks(saved_models, tmp_path, capsys):
    (tmp_path / "room.txt").write_text("#######\n#S....#\n#.....#\n#....G#\n#######\n")
    out = tmp_path / "room.png"
    learner = str(saved_models / "learner.zip")
    assert (
        main(["render", learner, "--algo", "goal_seeker", "--map", str(tmp_path / "room.txt"), "--out", str(out)]) == 0
    )
    goal_line = next(line for line in capsys.readouterr().out.splitlines() if line.strip().startswith("goal "))
    assert goal_line.split()[-2:] == ["(3,", "5)"]  # the map's G, not a random cell


def test_render_takes_a_goal_map_by_its_name_and_a_file_of_that_name_first(saved_models, tmp_path, capsys, monkeypatch):
    learner = str(saved_models / "learner.zip")
    monkeypatch.chdir(tmp_path)
    by_name = ["render", learner, "--algo", "bug_seeker", "--map", "u_shape", "--out", "u.png"]
    assert main(by_name) == 0
    printed = capsys.readouterr().out
    goal = envs.maps.marked_goal(envs.GOAL_MAPS["u_shape"])
    goal_line = next(line for line in printed.splitlines() if line.strip().startswith("goal "))
    assert goal_line.split()[-2:] == [f"({goal[0]},", f"{goal[1]})"]  # the named map's G
    (tmp_path / "u_shape").write_text("#######\n#S....#\n#....G#\n#######\n")  # a file of that name is the map
    assert main([*by_name[:-1], "u2.png"]) == 0
    goal_line = next(line for line in capsys.readouterr().out.splitlines() if line.strip().startswith("goal "))
    assert goal_line.split()[-2:] == ["(2,", "5)"]


def test_train_on_a_map_with_movers_prints_the_evaluate_command_of_its_own_flights(tmp_path, capsys):
    grid = tmp_path / "movers.txt"
    grid.write_text("\n".join(["S" + "." * 19, ".>" + "." * 18, *(["." * 20] * 8), ".v" + "." * 18, *(["." * 20] * 9)]))
    out = tmp_path / "fm.zip"
    argv = ["train", "--map", str(grid), "--timesteps", "300", "--beams", "3", "--tensorboard-log", ""]
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"the same flights again       sb3-adverse evaluate {out} --movers 0 --sensor-noise 0.0\n" in printed
    assert main(["evaluate", str(out), "--movers", "0", "--sensor-noise", "0.0"]) == 0
    assert len(flight_figures(printed)) == 2 and flight_figures(capsys.readouterr().out) == flight_figures(printed)
    assert main(["evaluate", str(out)]) == 0  # the world it learned in: the map's two movers
    assert "2 movers, sensor noise 0.0: the world it learned in)" in capsys.readouterr().out


def test_a_dangling_link_on_the_way_to_out_is_refused_before_learning(tmp_path):
    (tmp_path / "dl").symlink_to(tmp_path / "nowhere")
    with pytest.raises(SystemExit, match=r"--out: cannot write to .*dl \(.*dl is a symbolic link to nothing\)"):
        main(["train", "--out", str(tmp_path / "dl" / "m.zip"), "--tensorboard-log", ""])
    with pytest.raises(SystemExit, match=r"--tensorboard-log: cannot write to .*dl \(.*symbolic link to nothing\)"):
        main(["train", "--out", str(tmp_path / "m.zip"), "--tensorboard-log", str(tmp_path / "dl")])
