"""The Zenoh bus: key expressions, versioned payloads, session set-up and command checking.

`keys`, `schema`, `command_check` and `text` (how messages word members and values) are pure (no
zenoh import); `session` builds and opens zenoh sessions from typed settings; `team_bus` is the
thin adapter the processes publish and subscribe through.
"""
