"""The analysis layer: what the runs of a study show.

- `results`: run directories as the analysis reads them (`find_runs`, `RunResult`);
- `tables`: steps to criterion per cell, median over seeds with a bootstrap interval,
  as markdown and LaTeX;
- `curves`: the learning curves;
- `aggregate`: across tasks: ordering, ranks, probability of improvement, profiles;
- `report`: the command line, `python -m torchrl_actionspaces.analysis`, writing them all;
- `ablation`, `beside`, `paper`: the ablation's table, a second study beside the first,
  the paper's Table I beside both;
- `robustness`: the robustness study's tables from its evaluations.

It reads records and runs nothing: of the library it imports the records, the registry
and a run's settings (`training.config`, `training.profiles`), of the studies their
definitions (`torchrl_actionspaces.study`). The library imports nothing of it.
"""
