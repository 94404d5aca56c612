"""The ground every node stands on: the topic contract, the session configuration, the DDS profile, the seed
streams and the node runtime. It imports the pure cores (to convert their objects) and no node."""
