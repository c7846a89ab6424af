mode: labelprop
