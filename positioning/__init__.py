"""The positioning service: ceiling cameras and their fusion center (Section 4.5).

Importing the package registers its messages (:mod:`positioning.messages`).
"""

from positioning import messages as _messages  # noqa: F401  (registers the message types)
