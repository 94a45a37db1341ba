"""The one base class of user mistakes: bad config, input files, tasks, or a damaged workspace."""


class ReachnavError(Exception):
    """An error in what the user gave or has on disk; the CLI prints it as one line.

    Anything else that escapes a stage is a bug in reachnav and shows its traceback.
    """
