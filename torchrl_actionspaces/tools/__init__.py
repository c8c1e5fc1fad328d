"""The command-line programs on trained runs: `evaluate`, `export`, `compact`,
`convert_checkpoints`, `rerun` and `sac_checkpoints` (what a SAC run's checkpoints
hold), each `python -m torchrl_actionspaces.tools.<name>`."""
