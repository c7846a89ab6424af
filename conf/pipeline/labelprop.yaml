mode: labelprop
overlap: true   # the clusterer in a thread beside the accumulator's insert preparation (same results)
