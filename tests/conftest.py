"""Shared test configuration.

Tests mirror ``src/spmctl``: a test of ``spmctl/<package>/<module>.py`` lives in
``tests/<package>/test_<module>*.py``. Test modules are imported with pytest's ``importlib`` mode,
so two folders may hold files of the same name. Figures are drawn off-screen.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
