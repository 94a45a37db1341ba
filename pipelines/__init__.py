"""reachnav: robust visual-navigation supervision from Hamilton-Jacobi reachability."""
