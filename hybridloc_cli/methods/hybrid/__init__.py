"""The interval method (interval paper §V–VI): line selection, interval Hough, orientation, polygon, bounded LM."""
