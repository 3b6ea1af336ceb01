"""Danger-aware replanning: the request/answer messages, the path check and the planners."""
