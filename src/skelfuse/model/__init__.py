"""The data model every stage shares: skeleton definitions, recordings, calibrations, the
frames that flow between stages, and rigid-transform geometry. Imports nothing above it."""
