"""sdsef — globally stable motion policies from demonstrations (Euclideanizing Flows)."""
