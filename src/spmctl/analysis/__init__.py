"""Analysis: error metrics, motion-capture import, time alignment, tables, figures, reports."""
