"""System package: launch files, runner, MCAP recording and replay, Rerun bridge, studies."""
