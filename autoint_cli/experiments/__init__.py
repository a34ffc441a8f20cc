"""The supplement's experiments beyond rendering, each a pure function of a config dataclass."""
