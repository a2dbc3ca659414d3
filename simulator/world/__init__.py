"""The world the controller lives in, simulated: the historic-price replay, the ComEd-compatible
API, the simulated Powerwall, synthetic prices and the demo's embedded broker. Imports neither
training nor evaluation (docs/ARCHITECTURE.md)."""
