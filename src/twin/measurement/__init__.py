"""The accelerometer measurement chain: records and the sensor model, damage checks, estimation of
displacement and spin speed, and validation of the twin against a record."""
