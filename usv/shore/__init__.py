"""The shore link: keys and Zenoh configuration of the authenticated shore endpoint, and the
shore tools (``usv plan``, ``usv watch``, ``usv status``). See docs/shore.md."""
