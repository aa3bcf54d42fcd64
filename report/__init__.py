"""The reports: their prose, tables and figures, and the writers (Markdown, one HTML page).

Presentation only: the numbers come from :mod:`validation` (the science the report
presents); no Mitsuba, no jobs (``tests/test_architecture.py``).
"""
