"""Node groups from their JSON definitions (node_groups/ and node_groups/compositor/): the builder and its compact 'ops' form."""
