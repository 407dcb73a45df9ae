"""Second-thought copilot: motion-state classifier, critic, knowledge graph, state machine and the copilot node."""
