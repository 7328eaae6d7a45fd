"""What a run is: scenario files, expressions, references, disturbances."""
