"""The landing mission: state machine, vehicle-passing trigger, abort and retry."""
