"""The claims engine: paper plugins, claim kinds, statistics and three-way verdicts."""
