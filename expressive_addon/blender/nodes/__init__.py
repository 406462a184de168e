"""Node groups from their JSON definitions (node_groups/ and node_groups/compositor/): the builder and its compact 'ops' form."""

from . import node_builder, node_ops  # noqa: E402,F401  (node_ops registers the 'ops' form)
