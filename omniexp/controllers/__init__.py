"""Classical controllers: the reference pose controller, the floor for learned ones."""
