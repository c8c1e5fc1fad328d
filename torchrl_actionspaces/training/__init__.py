"""The training runtime the recipes share: settings (`config`, `profiles`), the training
env and its collector (`make`), run directories, logs and checkpoints (`runs`), trained
agents (`policy`), their evaluation episodes and videos (`evaluation`, `video`), the
exported actor format (`actors`), the off-policy loop (`replay_loop`) and portable mode."""
