"""Settings for the whole suite: property tests (hypothesis) are derandomized, keep no example
database and have no per-example deadline, so that no test depends on the machine's speed or
on a random seed."""

from hypothesis import settings

settings.register_profile("fleet", deadline=None, derandomize=True, database=None)
settings.load_profile("fleet")
