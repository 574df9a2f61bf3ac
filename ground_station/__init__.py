"""What the user holds: the ``slung`` CLI, mission files, MAVLink client, runners, reports."""

import contract  # noqa: F401  first: keys numba's cache folder before numba is imported
