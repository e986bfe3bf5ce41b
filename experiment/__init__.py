"""The paper's experiment end to end (`build.py demo`) and its error analysis (`build.py analyze`)."""
