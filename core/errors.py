"""The root of every error that crosses a package boundary.

Each package raises its own subclasses (storage, workspace, video, settings, every converter, curation,
export, the trainer, the viewer, the executors), so the command line catches `ActivescaleError` alone
and prints one message form: `activescale: error: …`.
"""


class ActivescaleError(Exception):
    """Something a person can act on: the message names the file, episode or option and what was wrong."""
