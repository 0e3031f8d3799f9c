"""Pure numerical functions shared by the components; nothing here knows of FMI."""
