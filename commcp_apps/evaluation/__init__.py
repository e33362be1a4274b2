"""Evaluation at scale: ``commcp eval run`` (many episodes against shared workers) and
``commcp eval report`` (metrics, Markdown and plots from the JSONL records)."""
