mode: labelprop
overlap: true   # the clusterer and the densifier in a thread beside the accumulator's insert preparation (same results)
