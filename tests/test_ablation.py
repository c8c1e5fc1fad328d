"""The ablation table and curves from settings' run directories with known answers, and
the committed ablation table from its committed runs."""

from pathlib import Path

from test_analysis import STEP, learns_after, png_size, write_run

from torchrl_actionspaces.analysis.ablation import (
    load_settings,
    main,
    readme_command,
    table_markdown,
)


def test_table_rows_per_setting_entries_per_seed(tmp_path, capsys):
    """A row per setting in --order; per controller each seed's steps to criterion in
    millions, or * with the final rolling score and the budget (or the steps so far)."""
    for seed, k in ((0, 10), (1, 20)):
        write_run(tmp_path / "lr", "ppo", "hammer", "impedance", seed, learns_after(k))
    write_run(tmp_path / "lr", "ppo", "hammer", "torque", 0, [0.5] * 40)
    write_run(tmp_path / "paper", "ppo", "hammer", "impedance", 0, [0.2] * 30, complete=False)
    assert main([str(tmp_path), "--out", str(tmp_path / "out"), "--order", "paper,lr"]) == 0
    table = (tmp_path / "out" / "table.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| ")]
    assert rows[0] == "| setting | impedance | torque |"
    assert rows[1] == "| paper | * (0.20 at 0.3M so far) |  |"
    reached = [(k + 8) * STEP / 1e6 for k in (10, 20)]
    assert rows[2] == f"| lr | {reached[0]:.2f}, {reached[1]:.2f} | * (0.50 at 0.5M) |"
    assert png_size(tmp_path / "out" / "curves.png")[0] > 400
    assert list(load_settings(tmp_path)) == ["lr", "paper"]  # default: alphabetical
    assert "### PPO, hammering" in table_markdown(load_settings(tmp_path))
    assert "wrote" in capsys.readouterr().out


def test_a_longer_run_read_at_the_ablations_budget(tmp_path):
    """--also adds the study's runs as a setting, --seeds keeps seeds 0 and 1, and
    --horizon ppo=300000 reads a 500k-step run as a 300k one: seed 0 reached the
    criterion at 180k (kept), seed 1 at 380k (not reached within 300k, where its rolling
    score is that of the 30 episodes ended by then, all 0)."""
    for seed, k in ((0, 10), (1, 30), (2, 5)):
        write_run(tmp_path / "study", "ppo", "hammer", "impedance", seed, learns_after(k))
    write_run(tmp_path / "study", "ppo", "pushing", "impedance", 0, learns_after(1))
    write_run(tmp_path / "ablation" / "paper", "ppo", "hammer", "impedance", 0, [0.1] * 30)
    argv = [str(tmp_path / "ablation"), "--out", str(tmp_path / "out"), "--order", "paper"]
    argv += ["--also", f"released={tmp_path / 'study'}", "--seeds", "0,1", "--tasks", "hammer"]
    assert main([*argv, "--horizon", "ppo=300000"]) == 0
    rows = (tmp_path / "out" / "table.md").read_text().splitlines()
    assert "| released | 0.18, * (0.00 at 0.3M) |" in rows
    assert "pushing" not in "".join(rows)
    assert main(argv) == 0  # no horizon: as run
    assert "| released | 0.18, 0.38 |" in (tmp_path / "out" / "table.md").read_text()


def test_the_committed_ablation_table_is_what_its_command_gives(tmp_path, monkeypatch):
    """docs/results/ablation/README.md's command, run over the committed runs, writes the
    committed table.md byte for byte."""
    results = Path(__file__).resolve().parents[1] / "docs" / "results"
    command = readme_command(results / "ablation" / "README.md")
    out = command.index("--out")
    command[out + 1] = str(tmp_path)
    monkeypatch.chdir(results.parents[1])  # the command's paths are from the repository
    assert main(command) == 0
    assert (tmp_path / "table.md").read_text() == (results / "ablation" / "table.md").read_text()
