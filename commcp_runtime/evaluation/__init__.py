"""Evaluation at scale: ``commcp bench run`` (many episodes against shared workers) and
``commcp bench report`` (metrics, Markdown and plots from the JSONL records)."""
