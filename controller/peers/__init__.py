"""The peers: each runs as its own process (``strata node NAME``). Thin wiring only:
the logic lives in hal/, controller/vision/, controller/learning/ and friends."""
