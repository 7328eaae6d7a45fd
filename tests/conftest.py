"""Settings for every test run.

Hypothesis draws its examples from a seed fixed per test (``derandomize``), so a run of the
suite, CI's included, fails only where every rerun fails. ``HYPOTHESIS_PROFILE=explore`` draws
fresh examples on every run instead, to search for new counterexamples.
"""

import os

from hypothesis import settings

settings.register_profile("default", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
