"""Experiment runners that write CSV/Markdown tables and plots (``drystack bench ...``)."""
