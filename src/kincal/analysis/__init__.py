"""What a set of poses can identify: identifiability, observability, error metrics, registration."""
