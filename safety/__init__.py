"""The torch-free safety layer after any multi-modal planner (issue 4). Never imports torch."""
