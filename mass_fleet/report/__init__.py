"""Run reports: result files and plots."""
