"""The companion computer's process: one agent's law, its vehicle link and its neighbour link."""
