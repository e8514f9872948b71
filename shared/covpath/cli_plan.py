"""``covpath`` commands for planning and evaluation: plan, evaluate, profile-figure."""
