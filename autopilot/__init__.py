"""Flight software: estimator, control chain, allocation, formation control, L1 layer.

Never imports ``simulator``: flight software cannot see the truth. What both sides agree on is
in ``contract`` (imported first: it keys numba's cache folder before any core imports numba).
"""

import contract  # noqa: F401
